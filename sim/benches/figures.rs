//! Stepping figures for `docs/bench.md`: a mixed fleet (every drive type in equal shares,
//! every robot driven by a held `twist`) at 1k–1M robots on 1 and 2 threads; the same
//! fleet right after every robot got a new command (the transient, uncached path);
//! resident memory per robot at 1M; spawning 100k robots. Medians of repeated runs in one
//! process. Writes `target/bench/figures.json`.
//!
//! `cargo bench -p fleetsim-sim --features parallel --bench figures`

mod common;

use common::record::{stats, Record};
use common::{fleet, recommand, specs, specs_from};
use fleetsim_sim::World;
use std::time::Instant;

const DT: f64 = 0.01;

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

fn pool(threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("a thread pool")
}

/// `reps` steps on `pool`: robot-steps per second over the run, and over its fastest
/// tenth of steps (each step timed on its own).
fn rate(world: &mut World, pool: &rayon::ThreadPool, reps: usize) -> (f64, f64) {
    let n = world.len() as f64;
    let mut times = Vec::with_capacity(reps);
    let t = Instant::now();
    pool.install(|| {
        for _ in 0..reps {
            let s = Instant::now();
            world.step(DT);
            times.push(s.elapsed().as_secs_f64());
        }
    });
    let run = n * reps as f64 / t.elapsed().as_secs_f64();
    times.sort_by(f64::total_cmp);
    (run, n / times[reps / 10])
}

fn main() {
    // `cargo bench` passes `--bench`. Words after `--` pick sections (`memory`, `step`,
    // `transient`, `commanded`, `frames`, `timeouts`, `spawn`); a partial run prints its figures and
    // leaves `figures.json` alone.
    let only: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with('-'))
        .collect();
    let run = |section: &str| only.is_empty() || only.iter().any(|o| o == section);
    let mut rec = Record::new();
    let pools = [pool(1), pool(2)];
    // Memory first, while the process is fresh: after the other sections the allocator's
    // state (freed blocks kept for reuse, glibc's raised mmap threshold) moves the figure
    // by several bytes per robot, from run to run.
    if run("memory") {
        memory(&mut rec, &pools[1]);
    }
    let sizes: &[usize] = if run("step") {
        &[1_000, 10_000, 100_000, 1_000_000]
    } else {
        &[]
    };
    for &n in sizes {
        let mut world = fleet(n);
        // Cruise: held commands, after 15 s of sim time, when even the torque-driven
        // robots' wheel rates have settled.
        pools[1].install(|| (0..1500).for_each(|_| world.step(DT)));
        // 1 and 2 threads alternate, so that the machine's noise hits both alike and each
        // pair gives a ratio.
        let reps = (20_000_000 / n).clamp(20, 5000);
        let (mut one, mut two, mut ratios, mut quiet) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for _ in 0..21 {
            let (a, a_fast) = rate(&mut world, &pools[0], reps);
            let (b, b_fast) = rate(&mut world, &pools[1], reps);
            one.push(a);
            two.push(b);
            ratios.push(b / a);
            quiet.push(b_fast / a_fast);
        }
        for (threads, rates) in [(1usize, one), (2, two)] {
            let r = stats(rates);
            rec.point(n, threads, r);
            rec.at_least(
                &format!("step, {n} robots, {threads} thread(s), held commands"),
                (n == 1_000_000 && threads == 2).then_some(("≥ 2e8", 2e8)),
                r,
                "robot-steps/s",
            );
        }
        let r = stats(ratios);
        rec.at_least(
            &format!("step, {n} robots, 2 threads / 1 thread (paired runs)"),
            (n == 100_000).then_some(("≥ 1.8", 1.8)),
            r,
            "×",
        );
        // What the code itself scales to, with the host's noise (another guest's load on
        // a vCPU, a worker waiting for its vCPU) left out: the ratio of each pair's
        // 10th-percentile step times.
        rec.figure(
            &format!("step, {n} robots, 2 threads / 1 thread, 10th-percentile step times"),
            None,
            stats(quiet),
            "×",
            None,
        );
    }

    // Lockstep requests of many steps: `step_many` takes 100 steps per call, each run of
    // robots all of them while it is in cache, and the threads meet once per call.
    for &n in sizes.iter().filter(|&&n| n >= 100_000) {
        let mut world = fleet(n);
        pools[1].install(|| world.step_many(DT, 1500));
        let (mut one, mut two, mut ratios) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..9 {
            let mut rate = |pool: &rayon::ThreadPool| {
                let t = Instant::now();
                pool.install(|| world.step_many(DT, 100));
                (n * 100) as f64 / t.elapsed().as_secs_f64()
            };
            let (a, b) = (rate(&pools[0]), rate(&pools[1]));
            one.push(a);
            two.push(b);
            ratios.push(b / a);
        }
        for (threads, rates) in [(1usize, one), (2, two)] {
            rec.figure(
                &format!("step, {n} robots, {threads} thread(s), 100 steps per call (lockstep)"),
                None,
                stats(rates),
                "robot-steps/s",
                None,
            );
        }
        rec.figure(
            &format!("step, {n} robots, 2 threads / 1 thread, 100 steps per call"),
            None,
            stats(ratios),
            "×",
            None,
        );
    }

    // What this machine's memory moves: a 256 MB copy on 2 threads, bytes read plus
    // bytes written per second (the ceiling of the 1M-robot step, whose hot columns are
    // twice the L3).
    if run("step") {
        use rayon::prelude::*;
        let n = 32 << 20;
        let src = vec![1.0f64; n];
        let mut dst = vec![0.0f64; n];
        let mut rates = Vec::new();
        for _ in 0..9 {
            let t = Instant::now();
            pools[1].install(|| {
                dst.par_chunks_mut(1 << 16)
                    .zip(src.par_chunks(1 << 16))
                    .for_each(|(d, s)| d.copy_from_slice(s))
            });
            rates.push(2.0 * (n * 8) as f64 / t.elapsed().as_secs_f64() / 1e9);
        }
        std::hint::black_box(&dst);
        rec.figure(
            "memory traffic of a 256 MB copy, 2 threads (read + written)",
            None,
            stats(rates),
            "GB/s",
            None,
        );
    }

    // The fixed cost of a step (a world this small steps on the calling thread): 7
    // robots, one in each drive type's store.
    if run("step") {
        let mut world = fleet(7);
        let mut times = Vec::new();
        for _ in 0..9 {
            let reps = 20_000;
            let t = Instant::now();
            (0..reps).for_each(|_| world.step(DT));
            times.push(t.elapsed().as_secs_f64() / reps as f64 * 1e6);
        }
        rec.figure(
            "one step of 7 robots (the fixed cost of a step)",
            None,
            stats(times),
            "µs",
            None,
        );
    }

    // The transient: the 10 steps after every robot got a new command, where no step is
    // cached and torque-driven wheels accelerate (commands applied outside the timing,
    // on the pool that steps, as the server applies them: see `commanded`).
    for threads in [1usize, 2].into_iter().filter(|_| run("transient")) {
        let n = 100_000;
        let mut world = fleet(n);
        let mut rates = Vec::new();
        for k in 0..9 {
            pools[threads - 1].install(|| recommand(&mut world, k));
            let t = Instant::now();
            pools[threads - 1].install(|| (0..10).for_each(|_| world.step(DT)));
            rates.push((n * 10) as f64 / t.elapsed().as_secs_f64());
        }
        rec.figure(
            &format!("step, {n} robots, {threads} thread(s), first 10 steps after new commands"),
            None,
            stats(rates),
            "robot-steps/s",
            None,
        );
    }

    // A commanded fleet: a new command for every robot every step (a controller or a
    // policy in the loop), so that no step is cached. Commands are applied by handle
    // between the steps, outside the timing, from inside the pool that steps (as the
    // server applies a batch: the threads that write a robot's inputs step it next);
    // 1 and 2 threads alternate in pairs.
    if run("commanded") {
        for &n in &[1_000usize, 10_000, 100_000, 1_000_000] {
            commanded(&mut rec, &pools, n);
        }
    }
    // The same per drive type: 100k robots of one type, 1 thread (where the time goes).
    if run("per-drive") {
        per_drive(&mut rec, &pools[0]);
    }

    // Frames of 10k robots: gathering the states, then encoding time and size, JSON
    // against binary.
    if run("frames") {
        frames(&mut rec);
    }
    if run("timeouts") {
        timeouts(&mut rec);
    }
    if run("spawn") {
        spawn(&mut rec);
    }
    if only.is_empty() {
        rec.write("figures");
    }
}

/// Steps of a fleet of `n` whose every robot gets a new command before every step (two
/// sets of twists, alternating), on 1 and 2 threads in pairs: robot-steps/s of the steps
/// alone, their ratio, and (once) of steps with the commands applied inside the timing.
fn commanded(rec: &mut Record, pools: &[rayon::ThreadPool; 2], n: usize) {
    let mut world = fleet(n);
    let handles = common::handles(&world, n);
    // Two sets of twists, alternating, so that no step is cached.
    let sets = common::alternating_twists(n);
    let batches = common::batches(&handles, &sets);
    let mut round = 0usize;
    let mut command = |world: &mut World| {
        world
            .command_handles(&batches[round & 1], |_| "", 0.0)
            .expect("valid commands");
        round += 1;
    };
    // Past the first transients (wheels at speed, steering near its set-points).
    for _ in 0..200 {
        command(&mut world);
        world.step(DT);
    }
    let reps = (2_000_000 / n).clamp(4, 400);
    let mut rate = |world: &mut World, pool: &rayon::ThreadPool| {
        let mut spent = 0.0;
        for _ in 0..reps {
            pool.install(|| command(world));
            let t = Instant::now();
            pool.install(|| world.step(DT));
            spent += t.elapsed().as_secs_f64();
        }
        (n * reps) as f64 / spent
    };
    let (mut one, mut two, mut ratios) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..11 {
        let (a, b) = (rate(&mut world, &pools[0]), rate(&mut world, &pools[1]));
        one.push(a);
        two.push(b);
        ratios.push(b / a);
    }
    for (threads, rates) in [(1usize, one), (2, two)] {
        let r = stats(rates);
        rec.point_of("commanded", n, threads, r);
        rec.at_least(
            &format!("step, {n} robots, {threads} thread(s), a new command every step"),
            (n == 100_000 && threads == 2).then_some(("≥ 1.5e8", 1.5e8)),
            r,
            "robot-steps/s",
        );
    }
    let r = stats(ratios);
    rec.at_least(
        &format!("step, {n} robots, 2 threads / 1 thread, a new command every step (paired)"),
        (n == 100_000).then_some(("≥ 1.8", 1.8)),
        r,
        "×",
    );
    if n == 100_000 {
        // What a loop pays per step: the commands (by handle, each checked) and the step.
        let mut rates = Vec::new();
        for _ in 0..11 {
            let t = Instant::now();
            for _ in 0..reps {
                pools[1].install(|| command(&mut world));
                pools[1].install(|| world.step(DT));
            }
            rates.push((n * reps) as f64 / t.elapsed().as_secs_f64());
        }
        rec.figure(
            &format!("commands applied and stepped, {n} robots, 2 threads"),
            None,
            stats(rates),
            "robot-steps/s",
            None,
        );
    }
}

/// 100k robots of each drive type alone, a new command for every robot every step, on
/// one thread.
fn per_drive(rec: &mut Record, pool: &rayon::ThreadPool) {
    let n = 100_000;
    for drive in common::drives() {
        let mut world = World::new();
        let mut specs = specs(n);
        for s in &mut specs {
            s.drive = drive;
        }
        world.spawn(specs, 0.0, 0.0).expect("valid fleet");
        let mut rates = Vec::new();
        for rep in 0..60 {
            pool.install(|| recommand(&mut world, rep % 2));
            let t = Instant::now();
            pool.install(|| world.step(DT));
            if rep >= 20 {
                rates.push(n as f64 / t.elapsed().as_secs_f64());
            }
        }
        rec.figure(
            &format!(
                "step, {n} {} robots, 1 thread, a new command every step",
                drive.kind().as_str()
            ),
            None,
            stats(rates),
            "robot-steps/s",
            None,
        );
    }
}

/// The command-timeout check the server makes after every step, 1M driven robots with
/// 0.5 s timeouts: while no command can have expired it is one comparison; a scan of every
/// robot (after a restamp) is what it costs otherwise.
fn timeouts(rec: &mut Record) {
    let mut world = World::new();
    let specs = specs(1_000_000)
        .into_iter()
        .map(|mut s| {
            s.command_timeout = Some(0.5);
            s
        })
        .collect();
    world.spawn(specs, 0.5, 0.0).expect("valid");
    recommand(&mut world, 0);
    for (name, restamp) in [("none due", false), ("full scan", true)] {
        let mut times = Vec::new();
        for _ in 0..21 {
            if restamp {
                world.restamp(0.0);
            }
            let t = Instant::now();
            std::hint::black_box(world.stop_stale(0.25));
            times.push(t.elapsed().as_secs_f64() * 1e6);
        }
        rec.figure(
            &format!("command-timeout check after a step, 1M driven robots, {name}"),
            None,
            stats(times),
            "µs",
            None,
        );
    }
}

fn frames(rec: &mut Record) {
    let world = fleet(10_000);
    let mut times = Vec::new();
    for _ in 0..21 {
        let t = Instant::now();
        std::hint::black_box(world.states());
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    rec.figure(
        "gather the states of 10k robots",
        None,
        stats(times),
        "ms",
        None,
    );
    let frame = fleetsim_proto::Frame {
        scans: Vec::new(),
        server: "s0".into(),
        step: world.steps(),
        time: world.time(),
        robots: world.states(),
        odometry: Vec::new(),
    };
    for (name, encode) in [
        ("json", fleetsim_proto::codec::FrameEncoding::Json),
        ("binary", fleetsim_proto::codec::FrameEncoding::Binary),
    ] {
        let mut times = Vec::new();
        let mut size = 0;
        for _ in 0..21 {
            let t = Instant::now();
            size = encode.encode(&frame).len();
            times.push(t.elapsed().as_secs_f64() * 1e3);
        }
        rec.figure(
            &format!("encode a 10k-robot frame, {name}"),
            None,
            stats(times),
            "ms",
            None,
        );
        rec.single(
            &format!("frame size per robot, {name}"),
            None,
            size as f64 / 1e4,
            "B",
            None,
        );
    }
}

/// Resident memory of a 1M-robot world, driven by held commands (every robot steady) as
/// the stepping figures run it: spawned in one batch, as from a config file, and spawned
/// in 100 batches of 10k, as by spawn requests.
///
/// The specs a spawn consumes are temporaries of the caller (a million `String` ids), and
/// the allocator keeps what they freed resident for reuse. So that the figure is the
/// world's and not theirs, a batch of the same specs is built and dropped before the
/// baseline: the spawn's own specs then reuse that memory, as they would in a server that
/// has read a config before.
fn memory(rec: &mut Record, pool: &rayon::ThreadPool) {
    for batch in [1_000_000usize, 10_000] {
        drop(std::hint::black_box(specs_from(0, batch)));
        let before = rss();
        let mut world = World::new();
        for start in (0..1_000_000).step_by(batch) {
            world
                .spawn(specs_from(start, batch), 0.0, 0.0)
                .expect("valid");
        }
        recommand(&mut world, 0);
        pool.install(|| (0..1500).for_each(|_| world.step(DT)));
        let per = (rss() - before) / world.len() as f64;
        let m = world.memory();
        eprintln!("memory: {m:?}");
        if batch == 1_000_000 {
            rec.single(
                "resident memory per robot, 1M robots spawned at once (as from a config)",
                Some("≤ 200"),
                per,
                "B",
                Some(per <= 200.0),
            );
            rec.single(
                "allocated by the world per robot, 1M robots",
                None,
                m.total() as f64 / world.len() as f64,
                "B",
                None,
            );
        } else {
            rec.single(
                "resident memory per robot, 1M robots spawned in batches of 10k",
                None,
                per,
                "B",
                None,
            );
        }
    }
}

fn spawn(rec: &mut Record) {
    let mut times = Vec::new();
    for _ in 0..5 {
        let s = specs(100_000);
        let t = Instant::now();
        let mut w = World::new();
        w.spawn(s, 0.5, 0.0).expect("valid");
        times.push(t.elapsed().as_secs_f64());
    }
    rec.figure(
        "spawn 100k robots into a world (specs built)",
        None,
        stats(times),
        "s",
        None,
    );
}
