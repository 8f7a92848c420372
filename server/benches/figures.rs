//! Figures for `docs/bench.md`: stepping throughput of a mixed fleet (every drive type in
//! equal shares) at 1k–1M robots on 1 and 2 threads, resident memory per robot at 1M,
//! and the time to spawn 100k robots. Medians of repeated runs in one process.
//!
//! `cargo bench -p fleetsim-server --no-default-features --features parallel --bench figures`

mod common;

use common::{fleet, specs};
use fleetsim_server::sim::World;
use std::time::Instant;

fn median(mut v: Vec<f64>) -> (f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[v.len() / 2], v[0], v[v.len() - 1])
}

/// Resident set size in bytes (Linux).
fn rss() -> f64 {
    std::fs::read_to_string("/proc/self/statm")
        .ok()
        .and_then(|s| {
            s.split_whitespace()
                .nth(1)
                .and_then(|p| p.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |pages| pages * 4096.0)
}

fn main() {
    // `cargo bench` passes `--bench`; nothing else is read.
    println!("| figure | median | min – max |");
    println!("|---|---|---|");
    for n in [1_000usize, 10_000, 100_000, 1_000_000] {
        let mut world = fleet(n);
        let mut per = Vec::new();
        for threads in [1usize, 2] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("pool");
            let reps = (20_000_000 / n).clamp(5, 2000);
            let mut rates = Vec::new();
            for _ in 0..9 {
                let t = Instant::now();
                pool.install(|| {
                    for _ in 0..reps {
                        world.step(0.01);
                    }
                });
                rates.push((n * reps) as f64 / t.elapsed().as_secs_f64());
            }
            let (m, lo, hi) = median(rates);
            per.push(m);
            println!(
                "| step, {n} robots, {threads} thread(s) | {:.3e} robot-steps/s | {:.3e} – {:.3e} |",
                m, lo, hi
            );
        }
        println!(
            "| step, {n} robots, 2 threads / 1 thread | {:.2} | |",
            per[1] / per[0]
        );
    }
    let before = rss();
    let world = fleet(1_000_000);
    let after = rss();
    println!(
        "| resident memory per robot, 1M robots | {:.0} B | |",
        (after - before) / world.len() as f64
    );
    drop(world);
    let mut times = Vec::new();
    for _ in 0..5 {
        let s = specs(100_000);
        let t = Instant::now();
        let mut w = World::new();
        w.spawn(s, 0.5, 0.0).expect("valid");
        times.push(t.elapsed().as_secs_f64());
    }
    let (m, lo, hi) = median(times);
    println!(
        "| spawn 100k robots into a world (specs built) | {:.3} s | {:.3} – {:.3} s |",
        m, lo, hi
    );
}
