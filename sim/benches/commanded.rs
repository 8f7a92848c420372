//! The commanded step for an instruction counter: 100k robots of one drive type (or the
//! mixed fleet) given a new twist before every step, `--warmup` steps past the first
//! transients, then `--steps` steps each through [`measured`], the one function `bench/instructions`
//! tells callgrind to count. Counted instructions do not move with the machine's load,
//! as this shared host's timings do (see bench/notes.md).
//!
//! `cargo bench -p fleetsim-sim --features parallel --bench commanded -- [--drive NAME|mixed] [--robots N] [--warmup N] [--steps N]`

mod common;

use common::{arg, drives, specs};
use fleetsim_sim::World;

const DT: f64 = 0.01;

/// One step of the world: the only code the instruction count covers.
#[inline(never)]
fn measured(world: &mut World) {
    world.step(DT);
}

fn main() {
    let drive: String = arg("--drive", "mixed".to_string());
    let n: usize = arg("--robots", 100_000);
    let steps: usize = arg("--steps", 10);
    let warmup: usize = arg("--warmup", 20);
    let mut specs = specs(n);
    if drive != "mixed" {
        let Some(d) = drives().into_iter().find(|d| d.kind().as_str() == drive) else {
            eprintln!(
                "error: no drive type `{drive}` (give one of the benchmark fleet's, or `mixed`)"
            );
            std::process::exit(2);
        };
        specs.iter_mut().for_each(|s| s.drive = d);
    }
    let mut world = World::new();
    world.spawn(specs, 0.0, 0.0).expect("the benchmark fleet");
    let handles = common::handles(&world, n);
    // Two sets of twists, alternating, so that no step is cached.
    let sets = common::alternating_twists(n);
    let batches = common::batches(&handles, &sets);
    let pool = common::pool(1);
    let mut times = Vec::with_capacity(steps);
    pool.install(|| {
        for r in 0..warmup + steps {
            world
                .command_handles(&batches[r & 1], |_| "", 0.0)
                .expect("valid commands");
            if r < warmup {
                world.step(DT);
            } else {
                let t = std::time::Instant::now();
                measured(&mut world);
                times.push(t.elapsed().as_secs_f64());
            }
        }
    });
    times.sort_by(f64::total_cmp);
    // The fastest step is the one least disturbed by the host's other load.
    let ns = |t: f64| t * 1e9 / n as f64;
    println!(
        "{drive}: {n} robots, {steps} measured steps: fastest {:.2} ns, median {:.2} ns per robot-step",
        times.first().map_or(f64::NAN, |&t| ns(t)),
        times.get(times.len() / 2).map_or(f64::NAN, |&t| ns(t)),
    );
}
