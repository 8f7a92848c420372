//! Lidar figures for `docs/bench.md`: 1,000 robots of the benchmark fleet, each with a
//! 360-beam lidar (range 30 m, noise on), in clusters of ten among 10,000 wall segments
//! in a 500 m × 500 m world; every robot scans at every step, so a step's time is a
//! round of 360,000 rays against the walls and the other robots. Rays per second on 1
//! and 2 threads, and the share of a 10 Hz publish tick such a round takes. Medians of
//! alternating runs in one process. Writes `target/bench/lidar.json`.
//!
//! `cargo bench -p fleetsim-sim --features parallel --bench lidar [-- --robots N]`

mod common;

use common::record::{stats, Record};
use common::{nudge_free, pool, recommand, robots_arg, specs, walls};
use fleetsim_proto::geometry::Collisions;
use fleetsim_proto::sensor::{LidarNoise, LidarSpec, SensorSpec};
use fleetsim_proto::Pose;
use fleetsim_sim::World;
use std::time::Instant;

const DT: f64 = 0.01;
const SIDE: f64 = 500.0;
const WALLS: usize = 10_000;
const BEAMS: u32 = 360;

fn lidar() -> SensorSpec {
    SensorSpec::Lidar(LidarSpec {
        id: "scan".into(),
        pose: [0.1, 0.0, 0.0],
        fov: std::f64::consts::TAU,
        beams: BEAMS,
        range_min: 0.05,
        range_max: 30.0,
        // Every step: each step is one round of scans.
        rate_hz: 1.0 / DT,
        noise: Some(LidarNoise {
            std: 0.01,
            dropout: 0.01,
        }),
    })
}

/// `n` robots in clusters of ten (2 × 5, 1.5 m apart) on a grid over the world, each
/// moved off any wall it was put on; with lidars or without.
fn world(n: usize, sensors: bool) -> World {
    let mut w = World::new();
    w.set_obstacles(&walls(SIDE, WALLS)).expect("walls");
    // Contact off: the figure is the scans' cost, not the contact pass's.
    w.set_collisions(Some(Collisions::Off));
    let clusters = n.div_ceil(10);
    let cols = (clusters as f64).sqrt().ceil() as usize;
    let spacing = SIDE / cols as f64;
    let mut placed = Vec::with_capacity(n);
    for (i, mut s) in specs(n).into_iter().enumerate() {
        let (c, k) = (i / 10, i % 10);
        let (x0, y0) = (
            (c % cols) as f64 * spacing + 0.5 * spacing + (k % 5) as f64 * 1.5,
            (c / cols) as f64 * spacing + 0.5 * spacing + (k / 5) as f64 * 1.5,
        );
        s.pose = Pose::new(
            x0,
            y0,
            (i as f64 * 2.399_963).rem_euclid(std::f64::consts::TAU),
        );
        assert!(
            nudge_free(&w, &mut s, 0.05, 0.45),
            "no free place for {}",
            s.id
        );
        if sensors {
            s.sensors = vec![lidar()];
        }
        placed.push(s);
    }
    w.spawn(placed, 0.0, 0.0).expect("a free fleet");
    recommand(&mut w, 0);
    w
}

/// Seconds per step, over `reps` steps.
fn per_step(w: &mut World, pool: &rayon::ThreadPool, reps: usize) -> f64 {
    let t = Instant::now();
    pool.install(|| {
        (0..reps).for_each(|_| {
            w.step(DT);
            // What a server does with them each tick: take them.
            std::hint::black_box(w.take_scans());
        })
    });
    t.elapsed().as_secs_f64() / reps as f64
}

fn main() {
    let n = robots_arg(1000);
    let pools = [pool(1), pool(2)];
    let mut with = world(n, true);
    let mut without = world(n, false);
    // Warm up, and count how the beams end.
    per_step(&mut with, &pools[1], 3);
    let (mut hits, mut beams) = (0usize, 0usize);
    for id in with.ids().map(String::from).collect::<Vec<_>>() {
        for (_, s) in with.scans(&id).unwrap_or_default() {
            beams += s.ranges.len();
            hits += s.ranges.iter().filter(|r| r.is_finite()).count();
        }
    }
    let rays = (n as u32 * BEAMS) as f64;
    println!(
        "lidar: {n} robots × {BEAMS} beams, {WALLS} walls in {SIDE} m × {SIDE} m, range 30 m: {:.0} % of beams return",
        100.0 * hits as f64 / beams.max(1) as f64
    );
    let reps = 10;
    let mut rec = Record::new();
    let (mut r1, mut r2, mut share) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..7 {
        let base = per_step(&mut without, &pools[1], reps);
        let t2 = per_step(&mut with, &pools[1], reps);
        let t1 = per_step(&mut with, &pools[0], reps);
        // The step itself (no sensors) is taken out: what is left is the round of scans.
        r2.push(rays / (t2 - base).max(1e-9));
        r1.push(rays / (t1 - base).max(1e-9));
        // One round every 0.1 s of wall time at 10 Hz.
        share.push((t2 - base) / 0.1);
    }
    let r2s = stats(r2);
    rec.figure(
        &format!("lidar rays, {n} robots × {BEAMS} beams, {WALLS} walls + the robots, 2 threads"),
        Some("≥ 2e7"),
        r2s,
        "rays/s",
        Some(r2s.0 >= 2e7),
    );
    rec.figure("lidar rays, 1 thread", None, stats(r1), "rays/s", None);
    rec.figure(
        &format!("share of a 10 Hz publish tick: {n} robots scanning, 2 threads"),
        None,
        stats(share),
        "fraction",
        None,
    );
    rec.write("lidar");
}
