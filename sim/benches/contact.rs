//! Contact figures for `docs/bench.md`: the benchmark's mixed fleet spread over a
//! 1 km × 1 km world with 10,000 wall segments, contact on, stepped while about 1 % of the
//! robots stand stalled (a controller backs the longest-stalled robots off, see
//! [`Backoff`]); the same fleet with contact off, for the ratio; and the same fleet in a
//! world without geometry, which contact off must keep within 10 % of. Medians of
//! alternating runs in one process; only the steps are timed. Writes
//! `target/bench/contact.json`.
//!
//! `cargo bench -p fleetsim-sim --features parallel --bench contact [-- --robots N]`

mod common;

use common::record::{stats, Record};
use common::{nudge_free, pool, recommand, robots_arg, specs, twist_of, walls};
use fleetsim_proto::geometry::Collisions;
use fleetsim_proto::{Command, Pose, Twist};
use fleetsim_sim::World;
use std::collections::VecDeque;
use std::time::{Duration, Instant};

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
        // Nudge off any wall it was put on: up to 0.9 m from its grid place (at 100k
        // robots, 3.2 m apart, no robot needs more), and in a sparser fleet out to 0.3
        // of the spacing, well inside its cell.
        let reach = (0.3 * spacing).max(0.9);
        assert!(
            nudge_free(&w, &mut s, 0.1, reach),
            "no free place for {}",
            s.id
        );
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

/// An FNV-1a hash of every robot's pose bits and stall, in id order.
fn digest(w: &World) -> u64 {
    let mut states = w.states();
    states.sort_by(|a, b| a.id.cmp(&b.id));
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for s in &states {
        for v in [
            s.pose.x,
            s.pose.y,
            s.pose.theta,
            f64::from(u8::from(s.stalled)),
        ] {
            for byte in v.to_bits().to_le_bytes() {
                h = (h ^ u64::from(byte)).wrapping_mul(0x0100_0000_01b3);
            }
        }
    }
    h
}

fn stalled(w: &World) -> usize {
    w.states().iter().filter(|s| s.stalled).count()
}

/// A controller that keeps about `keep` robots of a [`common::fleet`] in contact, as a
/// fleet whose robots back off from what they meet: each step's new contacts join a
/// queue, and while more than `keep` robots are queued the longest-stalled one drives
/// its circle the other way (its `recommand` twist negated), which frees it.
struct Backoff {
    queue: VecDeque<usize>,
    keep: usize,
    /// Each robot's direction: `true` once reversed an odd number of times.
    reversed: Vec<bool>,
    /// Whether each robot is in the queue (a robot that meets something more while it
    /// stands stalled is queued once).
    queued: Vec<bool>,
}

impl Backoff {
    fn new(n: usize, keep: usize) -> Self {
        Backoff {
            queue: VecDeque::new(),
            keep,
            reversed: vec![false; n],
            queued: vec![false; n],
        }
    }

    /// Queue robot `id` (`r<i>`) stalled, unless it is queued.
    fn stalled(&mut self, id: &str) {
        let Some(i) = id.strip_prefix('r').and_then(|k| k.parse::<usize>().ok()) else {
            return;
        };
        if let Some(q) = self.queued.get_mut(i).filter(|q| !**q) {
            *q = true;
            self.queue.push_back(i);
        }
    }

    /// Take the world's new contacts and back the excess off (between steps: untimed).
    fn tend(&mut self, w: &mut World) {
        let (news, _) = w.take_contacts();
        for c in news {
            self.stalled(&c.robot);
        }
        while self.queue.len() > self.keep {
            let Some(i) = self.queue.pop_front() else {
                break;
            };
            self.queued[i] = false;
            self.reversed[i] = !self.reversed[i];
            // `recommand`'s round-0 twist for robot i, in the chosen direction.
            let mut t = twist_of(i, 0);
            if self.reversed[i] {
                t = Twist::new(-t.vx, -t.vy, -t.omega);
            }
            let _ = w.command(&format!("r{i}"), &Command::twist(t), 0.0);
        }
    }
}

/// Robot-steps per second over `reps` steps, each timed alone; between steps, `backoff`
/// (if any) tends the fleet.
fn rate(
    w: &mut World,
    pool: &rayon::ThreadPool,
    reps: usize,
    mut backoff: Option<&mut Backoff>,
) -> f64 {
    let mut spent = Duration::ZERO;
    for _ in 0..reps {
        let t = Instant::now();
        pool.install(|| w.step(DT));
        spent += t.elapsed();
        if let Some(b) = backoff.as_deref_mut() {
            b.tend(w);
        }
    }
    w.len() as f64 * reps as f64 / spent.as_secs_f64()
}

fn main() {
    let n = robots_arg(100_000);
    let pools = [pool(1), pool(2)];
    let fleet = placed(n);
    let mut on = world(&fleet, Some(Collisions::Stop));
    let mut held = world(&fleet, Some(Collisions::Stop));
    let mut off = world(&fleet, Some(Collisions::Off));
    let mut bare = world(&fleet, None);
    // Drive until about 1 % of the fleet stands at a contact (bounded: 60 s of sim time).
    let mut t = 0;
    while stalled(&on) * 100 < n && t < 6000 {
        pools[1].install(|| on.step(DT));
        pools[1].install(|| held.step(DT));
        off.step(DT);
        bare.step(DT);
        t += 1;
    }
    println!(
        "contact: {n} robots, {WALLS} walls, {:.2} % stalled after {:.2} s",
        100.0 * stalled(&on) as f64 / n as f64,
        t as f64 * DT
    );
    // From here on about 1 % stay stalled: those standing now are the first to back off.
    let mut backoff = Backoff::new(n, n / 100);
    let _ = on.take_contacts();
    for s in on.states().iter().filter(|s| s.stalled) {
        backoff.stalled(&s.id);
    }
    let mut shares = Vec::new();
    // Rounds of 100 steps: a round spans a good part of the cycle in which the claims
    // made together run out together (the breaches per step swing between ~150 and
    // ~1,400 over a few hundred steps), so that rounds compare like with like.
    let reps = 100;
    let mut rec = Record::new();
    let (mut on1, mut on2, mut off2, mut ratio) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut bare2, mut kept, mut held2) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..7 {
        on1.push(rate(&mut on, &pools[0], reps, Some(&mut backoff)));
        let a = rate(&mut on, &pools[1], reps, Some(&mut backoff));
        shares.push(stalled(&on) as f64 / n as f64);
        // As the previous rounds ran it: a round on each pool, the second timed.
        rate(&mut held, &pools[0], reps, None);
        held2.push(rate(&mut held, &pools[1], reps, None));
        let b = rate(&mut off, &pools[1], reps, None);
        let c = rate(&mut bare, &pools[1], reps, None);
        on2.push(a);
        off2.push(b);
        bare2.push(c);
        ratio.push(a / b);
        kept.push(b / c);
    }
    // The fleet's end state, as a digest: runs of two builds that should step alike
    // (a change that makes contact faster, say) print the same one.
    println!(
        "contact: digest of the stepped fleet's poses {:016x}",
        digest(&on)
    );
    let on2s = stats(on2);
    let (_, least, most) = stats(shares);
    rec.figure(
        &format!(
            "contact on, {n} robots, {WALLS} walls, {:.1}–{:.1} % stalled, 2 threads",
            100.0 * least,
            100.0 * most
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
    let at_end = 100.0 * stalled(&held) as f64 / n as f64;
    rec.figure(
        &format!("contact on, no robot backs off (1 % → {at_end:.0} % stalled), 2 threads"),
        None,
        stats(held2),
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
