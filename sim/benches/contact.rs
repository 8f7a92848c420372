//! Contact figures for `docs/bench.md`: the benchmark's mixed fleet spread over a
//! 1 km × 1 km world with 10,000 wall segments, contact on, stepped once about 1 % of the
//! robots stand stalled; the same fleet with contact off, for the ratio; and the same
//! fleet in a world without geometry, which contact off must keep within 10 % of. Medians of
//! alternating runs in one process. Writes `target/bench/contact.json`.
//!
//! `cargo bench -p fleetsim-sim --features parallel --bench contact [-- --robots N]`

mod common;

use common::record::{stats, Record};
use common::{nudge_free, pool, recommand, robots_arg, specs, walls};
use fleetsim_proto::geometry::Collisions;
use fleetsim_proto::Pose;
use fleetsim_sim::World;
use std::time::Instant;

const DT: f64 = 0.01;
const SIDE: f64 = 1000.0;
const WALLS: usize = 10_000;

/// `n` robots on a grid over the world, each moved along its row until it is free of
/// every wall.
fn placed(n: usize) -> Vec<fleetsim_proto::RobotSpec> {
    let mut w = World::new();
    w.set_obstacles(&walls(SIDE, WALLS)).expect("walls");
    let cols = (n as f64).sqrt().ceil() as usize;
    let spacing = SIDE / cols as f64;
    let mut placed = Vec::with_capacity(n);
    for (i, mut s) in specs(n).into_iter().enumerate() {
        let (r, c) = (i / cols, i % cols);
        let heading = (i as f64 * 2.399_963).rem_euclid(std::f64::consts::TAU);
        s.pose = Pose::new(
            (c as f64 + 0.5) * spacing,
            (r as f64 + 0.5) * spacing,
            heading,
        );
        // Nudge off any wall it was put on: up to 0.9 m from its grid place, well
        // inside its cell.
        nudge_free(&w, &mut s, 0.1);
        placed.push(s);
    }
    placed
}

/// The fleet `specs` among the walls with contact `mode`, or (`None`) in a world
/// without geometry, as before worlds had any.
fn world(specs: &[fleetsim_proto::RobotSpec], mode: Option<Collisions>) -> World {
    let mut w = World::new();
    if let Some(mode) = mode {
        w.set_obstacles(&walls(SIDE, WALLS)).expect("walls");
        w.set_collisions(Some(mode));
    }
    w.spawn(specs.to_vec(), 0.0, 0.0).expect("a free fleet");
    recommand(&mut w, 0);
    w
}

fn stalled(w: &World) -> usize {
    w.states().iter().filter(|s| s.stalled).count()
}

fn rate(w: &mut World, pool: &rayon::ThreadPool, reps: usize) -> f64 {
    let t = Instant::now();
    pool.install(|| (0..reps).for_each(|_| w.step(DT)));
    w.len() as f64 * reps as f64 / t.elapsed().as_secs_f64()
}

fn main() {
    let n = robots_arg(100_000);
    let pools = [pool(1), pool(2)];
    let fleet = placed(n);
    let mut on = world(&fleet, Some(Collisions::Stop));
    let mut off = world(&fleet, Some(Collisions::Off));
    let mut bare = world(&fleet, None);
    // Drive until about 1 % of the fleet stands at a contact (bounded: 60 s of sim time).
    let mut t = 0;
    while stalled(&on) * 100 < n && t < 6000 {
        pools[1].install(|| on.step(DT));
        off.step(DT);
        bare.step(DT);
        t += 1;
    }
    let in_contact = stalled(&on) as f64 / n as f64;
    println!(
        "contact: {n} robots, {WALLS} walls, {:.2} % stalled after {:.2} s",
        100.0 * in_contact,
        t as f64 * DT
    );
    // Rounds of 100 steps: a round spans a good part of the cycle in which the claims
    // made together run out together (the breaches per step swing between ~150 and
    // ~1,400 over a few hundred steps), so that rounds compare like with like.
    let reps = 100;
    let mut rec = Record::new();
    let (mut on1, mut on2, mut off2, mut ratio) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut bare2, mut kept) = (Vec::new(), Vec::new());
    for _ in 0..7 {
        on1.push(rate(&mut on, &pools[0], reps));
        let a = rate(&mut on, &pools[1], reps);
        let b = rate(&mut off, &pools[1], reps);
        let c = rate(&mut bare, &pools[1], reps);
        on2.push(a);
        off2.push(b);
        bare2.push(c);
        ratio.push(a / b);
        kept.push(b / c);
    }
    let on2s = stats(on2);
    rec.figure(
        &format!(
            "contact on, {n} robots, {WALLS} walls, {:.1} % stalled, 2 threads",
            100.0 * in_contact
        ),
        Some("≥ 5e7"),
        on2s,
        "robot-steps/s",
        Some(on2s.0 >= 5e7),
    );
    rec.figure(
        "contact on, 1 thread",
        None,
        stats(on1),
        "robot-steps/s",
        None,
    );
    rec.figure(
        "contact off (same fleet and walls), 2 threads",
        None,
        stats(off2),
        "robot-steps/s",
        None,
    );
    rec.figure(
        "the same fleet in a world without geometry, 2 threads",
        None,
        stats(bare2),
        "robot-steps/s",
        None,
    );
    let kept = stats(kept);
    rec.figure(
        "contact off among the walls / no geometry, 2 threads (same run)",
        Some("≥ 0.9"),
        kept,
        "ratio",
        Some(kept.0 >= 0.9),
    );
    rec.figure(
        "contact on / off, 2 threads",
        None,
        stats(ratio),
        "ratio",
        None,
    );
    rec.write("contact");
}
