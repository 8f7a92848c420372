//! Contact against closed forms: a robot stops at first contact with a wall or another
//! robot (within 1 mm), stalls, is freed by a command that moves it away; corners,
//! doorways, cascades; spawning into occupied space; bit-identity across thread counts.

mod common;

use common::{diff_p, robot, DT};
use fleetsim_proto::geometry::{Collisions, Footprint, Obstacle};
use fleetsim_proto::{Command, DriveSpec, ErrorCode, Pose, RobotSpec};
use fleetsim_sim::World;

const R: f64 = 0.25;

/// A differential robot with a disc footprint of radius [`R`] at (x, y) heading θ.
fn disc(id: &str, x: f64, y: f64, theta: f64) -> RobotSpec {
    let mut s = robot(id, DriveSpec::Differential(diff_p()), Pose { x, y, theta });
    s.footprint = Some(Footprint::Circle {
        radius: R,
        offset: [0.0, 0.0],
    });
    s
}

fn wall(id: &str, a: [f64; 2], b: [f64; 2]) -> Obstacle {
    Obstacle::Segment {
        id: Some(id.into()),
        a,
        b,
    }
}

fn forward(world: &mut World, id: &str, v: f64) {
    world
        .command(id, &Command::Wheels { left: v, right: v }, 0.0)
        .expect("command");
}

fn x_of(world: &World, id: &str) -> f64 {
    world.state(id).expect("robot").pose.x
}

/// Step until `id` stalls (at most `limit` steps); the step count.
fn until_stalled(world: &mut World, id: &str, limit: usize) -> usize {
    for n in 1..=limit {
        world.step(DT);
        if world.state(id).expect("robot").stalled {
            return n;
        }
    }
    panic!("{id} never stalled in {limit} steps");
}

#[test]
fn a_robot_stops_at_a_wall_after_the_closed_form_time() {
    let (d, v) = (3.0, 0.47);
    let mut world = World::new();
    world
        .set_obstacles(&[wall("east", [d, -5.0], [d, 5.0])])
        .expect("obstacles");
    world
        .spawn(vec![disc("r", 0.0, 0.0, 0.0)], 0.0, 0.0)
        .expect("spawn");
    forward(&mut world, "r", v);
    let steps = until_stalled(&mut world, "r", 10_000);
    // The contact falls within the step that reaches (d − r)/v.
    let t_contact = (d - R) / v;
    assert_eq!(
        steps,
        (t_contact / DT).ceil() as usize,
        "stalled in the wrong step"
    );
    let x = x_of(&world, "r");
    assert!(
        x <= d - R && x > d - R - 1e-3,
        "stopped at {x}, contact at {}",
        d - R
    );
    let s = world.state("r").expect("robot");
    assert_eq!(s.contacts, ["east"]);
    assert_eq!(s.twist.vx, 0.0, "its wheels stopped");
    // Driving on does not push it through; it stays stalled.
    forward(&mut world, "r", v);
    for _ in 0..100 {
        world.step(DT);
    }
    let x2 = x_of(&world, "r");
    assert!(x2 <= d - R && x2 >= x - 1e-12, "moved to {x2}");
    assert!(world.state("r").expect("robot").stalled);
    // A reverse command frees it.
    forward(&mut world, "r", -v);
    world.step(DT);
    let s = world.state("r").expect("robot");
    assert!(!s.stalled && s.contacts.is_empty(), "{s:?}");
    assert!((s.pose.x - (x2 - v * DT)).abs() < 1e-12);
}

#[test]
fn the_encoders_count_the_contact_step_up_to_the_contact_only() {
    // At 0.95 m/s a step covers 9.5 mm and the contact falls half-way through one: had
    // the encoders counted the whole step, the estimate would run 4.75 mm ahead of the
    // truth. Noise-free encoders of 4096 counts a revolution (a count is 77 µm of rim).
    let (d, v) = (3.0, 0.95);
    let mut world = World::new();
    world
        .set_obstacles(&[wall("east", [d, -5.0], [d, 5.0])])
        .expect("obstacles");
    let mut spec = disc("r", d - R - (143.5 * v * DT), 0.0, 0.0);
    spec.odometry = Some(fleetsim_proto::OdometrySpec::default());
    world.spawn(vec![spec], 0.0, 0.0).expect("spawn");
    forward(&mut world, "r", v);
    let steps = until_stalled(&mut world, "r", 1000);
    assert_eq!(steps, 144, "stalled in the wrong step");
    let count = std::f64::consts::TAU * diff_p().wheel_radius / 4096.0;
    let o = world.odom_state("r").expect("odometry");
    assert!(
        (o.pose.x - o.truth.x).abs() < 2.0 * count && o.position_error < 2.0 * count,
        "estimate {} against the truth {}",
        o.pose.x,
        o.truth.x
    );
    // Stalled, pushing on: the wheels stand still and count nothing.
    for _ in 0..50 {
        forward(&mut world, "r", v);
        world.step(DT);
    }
    let later = world.odom_state("r").expect("odometry");
    assert_eq!(later.pose, o.pose, "the estimate moved while stalled");
    assert!(world.state("r").expect("robot").stalled);
}

/// Discs `a` at the origin facing +x and `b` at x = `apart` facing it, contact on,
/// driven at each other at `va` and `vb`.
fn head_on(apart: f64, va: f64, vb: f64) -> World {
    let mut world = World::new();
    world.set_collisions(Some(Collisions::Stop));
    world
        .spawn(
            vec![
                disc("a", 0.0, 0.0, 0.0),
                disc("b", apart, 0.0, std::f64::consts::PI),
            ],
            0.0,
            0.0,
        )
        .expect("spawn");
    forward(&mut world, "a", va);
    forward(&mut world, "b", vb);
    world
}

/// `a` and `b` stand touching (within 1 mm), both stalled, each naming the other;
/// where `a` stands.
fn assert_met(world: &World) -> f64 {
    let (xa, xb) = (x_of(world, "a"), x_of(world, "b"));
    let gap = xb - xa - 2.0 * R;
    assert!(
        (0.0..1e-3).contains(&gap),
        "a at {xa}, b at {xb}: gap {gap}"
    );
    let (sa, sb) = (world.state("a").expect("a"), world.state("b").expect("b"));
    assert!(sa.stalled && sb.stalled, "{sa:?} {sb:?}");
    assert_eq!(sa.contacts, ["b"]);
    assert_eq!(sb.contacts, ["a"]);
    xa
}

#[test]
fn two_robots_head_on_stop_touching() {
    let mut world = head_on(4.0, 0.5, 0.3);
    until_stalled(&mut world, "a", 10_000);
    let xa = assert_met(&world);
    // They met where the closed form says: a covers 0.5/0.8 of the free distance.
    let free = 4.0 - 2.0 * R;
    assert!((xa - free * 0.5 / 0.8).abs() < 1e-3, "a at {xa}");
}

/// Two robots whose step would take each through the other, their end poses apart
/// (each ends where the other began): they meet half-way, touching, both stalled.
#[test]
fn robots_that_would_pass_through_each_other_within_a_step_meet() {
    let mut world = head_on(1.0, 1.0, 1.0);
    // One step of 1 s: 1 m each, a to x = 1 and b to x = 0 had nothing stopped them.
    world.step(1.0);
    let xa = assert_met(&world);
    assert!((xa - (0.5 - R)).abs() < 1e-3, "a at {xa}");
}

/// A robot stopped by its turn (turning in place into a wall, its default box
/// footprint) stays stalled while it stands there and its contact is reported once,
/// though the steps after round its pose again (by an ulp).
#[test]
fn a_robot_stopped_turning_stays_stalled_while_it_stands() {
    let mut world = World::new();
    world
        .set_obstacles(&[wall("east", [2.0, -3.0], [2.0, 3.0])])
        .expect("obstacles");
    let spec = robot(
        "d",
        DriveSpec::Differential(diff_p()),
        Pose {
            x: 1.8,
            y: 0.0,
            theta: 0.0,
        },
    );
    world.spawn(vec![spec], 0.0, 0.0).expect("spawn");
    world
        .command(
            "d",
            &Command::Wheels {
                left: -0.2,
                right: 0.2,
            },
            0.0,
        )
        .expect("command");
    until_stalled(&mut world, "d", 1000);
    let at = world.state("d").expect("d").pose;
    for n in 0..50 {
        world.step(DT);
        let s = world.state("d").expect("d");
        assert!(s.stalled && s.contacts == ["east"], "step {n} after: {s:?}");
        assert!((s.pose.theta - at.theta).abs() < 1e-12, "it turned: {s:?}");
    }
    // Pushing on at the wall is the same contact, not a new one.
    world
        .command(
            "d",
            &Command::Wheels {
                left: -0.2,
                right: 0.2,
            },
            0.0,
        )
        .expect("command");
    for _ in 0..10 {
        world.step(DT);
    }
    let (contacts, _) = world.take_contacts();
    assert_eq!(contacts.len(), 1, "{contacts:?}");
    assert!(world.state("d").expect("d").stalled);
}

/// A robot that has claimed much room, and a newcomer beside it that moves within what
/// is left and stops: the first, driving at it, still stops at the contact (the
/// newcomer's checked steps make it claim afresh, or it would drive on unchecked).
#[test]
fn a_robot_with_a_large_claim_stops_at_a_newcomer_beside_it() {
    let mut world = World::new();
    world.set_collisions(Some(Collisions::Stop));
    world
        .spawn(vec![disc("n", 0.0, 0.0, 0.0)], 0.0, 0.0)
        .expect("spawn");
    // Alone, n claims the most room a claim takes (1 m).
    world.step(DT);
    // a stands 1.2 m from n, within n's claim's reach of it.
    let gap = 1.2;
    world
        .spawn(
            vec![disc("a", 2.0 * R + gap, 0.0, std::f64::consts::PI)],
            0.0,
            0.0,
        )
        .expect("spawn");
    world.step(DT);
    // a moves 0.4 m towards n and stops.
    forward(&mut world, "a", 0.5);
    for _ in 0..80 {
        world.step(DT);
    }
    forward(&mut world, "a", 0.0);
    world.step(DT);
    let xa = x_of(&world, "a");
    assert!((xa - (2.0 * R + gap - 0.4)).abs() < 1e-9, "a at {xa}");
    assert!(!world.state("a").expect("a").stalled);
    // n drives at a: 0.8 m of free way, less than the claim it first had.
    forward(&mut world, "n", 0.5);
    let steps = until_stalled(&mut world, "n", 1000);
    let (xn, xa) = (x_of(&world, "n"), x_of(&world, "a"));
    let between = xa - xn - 2.0 * R;
    assert!(
        (0.0..1e-3).contains(&between),
        "gap {between} after {steps} steps"
    );
    assert_eq!(world.state("n").expect("n").contacts, ["a"]);
}

#[test]
fn a_robot_stopped_in_the_way_stops_the_one_behind() {
    let mut world = World::new();
    world
        .set_obstacles(&[wall("east", [5.0, -5.0], [5.0, 5.0])])
        .expect("obstacles");
    world
        .spawn(
            vec![disc("lead", 3.0, 0.0, 0.0), disc("tail", 1.0, 0.0, 0.0)],
            0.0,
            0.0,
        )
        .expect("spawn");
    forward(&mut world, "lead", 1.0);
    forward(&mut world, "tail", 1.0);
    until_stalled(&mut world, "tail", 10_000);
    let (xl, xt) = (x_of(&world, "lead"), x_of(&world, "tail"));
    assert!(xl <= 5.0 - R && xl > 5.0 - R - 1e-3, "lead at {xl}");
    let gap = xl - xt - 2.0 * R;
    assert!((0.0..1e-3).contains(&gap), "gap {gap}");
    assert_eq!(
        world.state("lead").expect("lead").contacts,
        ["east", "tail"]
    );
    assert_eq!(world.state("tail").expect("tail").contacts, ["lead"]);
}

#[test]
fn a_corner_stops_a_diagonal_approach_and_a_doorway_admits_only_the_narrow() {
    let mut world = World::new();
    world
        .set_obstacles(&[
            Obstacle::Polyline {
                id: Some("corner".into()),
                points: vec![[4.0, -4.0], [4.0, 4.0], [-4.0, 4.0]],
            },
            // A wall at x = 10 with a 0.6 m doorway at y ∈ [-0.3, 0.3].
            wall("upper", [10.0, 0.3], [10.0, 5.0]),
            wall("lower", [10.0, -5.0], [10.0, -0.3]),
        ])
        .expect("obstacles");
    world
        .spawn(
            vec![disc("c", 0.0, 0.0, std::f64::consts::FRAC_PI_4)],
            0.0,
            0.0,
        )
        .expect("spawn");
    forward(&mut world, "c", 1.0);
    until_stalled(&mut world, "c", 10_000);
    let p = world.state("c").expect("c").pose;
    // It touches both walls at once at the corner, 1 mm at most short of each.
    assert!(
        (4.0 - R - p.x) < 1e-3 && (4.0 - R - p.y) < 1e-3 && p.x <= 4.0 - R,
        "{p:?}"
    );

    let mut wide = disc("wide", 7.0, 0.0, 0.0);
    wide.footprint = Some(Footprint::Circle {
        radius: 0.35,
        offset: [0.0, 0.0],
    });
    world.spawn(vec![wide], 0.0, 0.0).expect("spawn");
    forward(&mut world, "wide", 1.0);
    until_stalled(&mut world, "wide", 10_000);
    let x = x_of(&world, "wide");
    // It stops against the door's edges: 0.35 from the edge points at y = ±0.3.
    let expect = 10.0 - (0.35f64.powi(2) - 0.3f64.powi(2)).sqrt();
    assert!(
        x <= expect && x > expect - 1e-3,
        "wide at {x}, contact at {expect}"
    );
    world.despawn("wide");
    let mut narrow = disc("narrow", 7.0, 0.0, 0.0);
    narrow.footprint = Some(Footprint::Circle {
        radius: 0.2,
        offset: [0.0, 0.0],
    });
    world.spawn(vec![narrow], 0.0, 0.0).expect("spawn");
    forward(&mut world, "narrow", 1.0);
    for _ in 0..600 {
        world.step(DT);
    }
    assert!(x_of(&world, "narrow") > 12.0, "the narrow one passed");
    assert!(!world.state("narrow").expect("narrow").stalled);
}

#[test]
fn spawning_into_occupied_space_is_refused() {
    let mut world = World::new();
    world
        .set_obstacles(&[Obstacle::Box {
            id: Some("shelf".into()),
            center: [5.0, 0.0],
            size: [2.0, 1.0],
            heading: 0.0,
        }])
        .expect("obstacles");
    let e = world
        .spawn(vec![disc("inside", 5.0, 0.0, 0.0)], 0.0, 0.0)
        .expect_err("inside a box");
    assert_eq!(e.code, ErrorCode::Occupied);
    assert!(e.message.contains("shelf"), "{}", e.message);
    let e = world
        .spawn(vec![disc("edge", 3.9, 0.0, 0.0)], 0.0, 0.0)
        .expect_err("across its edge");
    assert_eq!(e.code, ErrorCode::Occupied);
    world
        .spawn(vec![disc("a", 0.0, 0.0, 0.0)], 0.0, 0.0)
        .expect("free");
    let e = world
        .spawn(vec![disc("b", 0.3, 0.0, 0.0)], 0.0, 0.0)
        .expect_err("on a robot");
    assert_eq!(e.code, ErrorCode::Occupied);
    assert!(e.message.contains("\"a\""), "{}", e.message);
    let e = world
        .spawn(
            vec![disc("c", 0.0, 2.0, 0.0), disc("d", 0.0, 2.1, 0.0)],
            0.0,
            0.0,
        )
        .expect_err("on each other");
    assert_eq!(e.code, ErrorCode::Occupied);
    assert!(world.state("c").is_none(), "a refused batch spawns nothing");
    // A robot with contact off goes anywhere.
    let mut ghost = disc("ghost", 5.0, 0.0, 0.0);
    ghost.collisions = Some(Collisions::Off);
    world.spawn(vec![ghost], 0.0, 0.0).expect("contact off");
}

/// A crowd of robots driving into each other and into walls, on `threads` threads.
fn crowd(threads: usize) -> Vec<fleetsim_proto::RobotState> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("pool");
    pool.install(|| {
        let mut world = World::new();
        world
            .set_obstacles(&[Obstacle::Polyline {
                id: Some("pen".into()),
                points: vec![
                    [-1.0, -1.0],
                    [21.0, -1.0],
                    [21.0, 21.0],
                    [-1.0, 21.0],
                    [-1.0, -1.0],
                ],
            }])
            .expect("obstacles");
        let mut specs = Vec::new();
        for i in 0..20 {
            for j in 0..20 {
                let theta = ((i * 7 + j * 13) % 16) as f64 * std::f64::consts::TAU / 16.0;
                specs.push(disc(&format!("r{i}_{j}"), i as f64, j as f64, theta));
            }
        }
        world.set_collisions(Some(Collisions::Stop));
        let ids: Vec<String> = specs.iter().map(|s| s.id.clone()).collect();
        world.spawn(specs, 0.0, 0.0).expect("spawn");
        for (k, id) in ids.iter().enumerate() {
            let (l, r) = (0.3 + 0.05 * (k % 5) as f64, 0.3 + 0.07 * (k % 3) as f64);
            world
                .command(id, &Command::Wheels { left: l, right: r }, 0.0)
                .expect("cmd");
        }
        for _ in 0..300 {
            world.step(DT);
        }
        world.states()
    })
}

#[test]
fn contacts_are_bit_identical_on_any_thread_count() {
    let one = crowd(1);
    let stalled = one.iter().filter(|s| s.stalled).count();
    assert!(
        stalled > 50,
        "only {stalled} robots in contact: the test tests little"
    );
    let two = crowd(2);
    for (a, b) in one.iter().zip(&two) {
        assert_eq!(a.pose.x.to_bits(), b.pose.x.to_bits(), "{}", a.id);
        assert_eq!(a.pose.y.to_bits(), b.pose.y.to_bits(), "{}", a.id);
        assert_eq!(a.contacts, b.contacts, "{}", a.id);
    }
    // And no two robots overlap, nor any robot the pen's walls.
    for (k, a) in one.iter().enumerate() {
        assert!(
            a.pose.x > -1.0 + R - 1e-9 && a.pose.x < 21.0 - R + 1e-9,
            "{a:?}"
        );
        for b in &one[k + 1..] {
            let d = (a.pose.x - b.pose.x).hypot(a.pose.y - b.pose.y);
            assert!(d >= 2.0 * R - 1e-9, "{} and {} overlap: {d}", a.id, b.id);
        }
    }
}

#[test]
fn a_default_footprint_is_the_drawn_body() {
    // A differential drive's default footprint is its body outline: 0.8 D long, centred
    // on the axle (D = 0.4 m: its front edge 0.16 m ahead).
    let mut world = World::new();
    world
        .set_obstacles(&[wall("east", [2.0, -5.0], [2.0, 5.0])])
        .expect("obstacles");
    world
        .spawn(
            vec![robot(
                "d",
                DriveSpec::Differential(diff_p()),
                Pose::default(),
            )],
            0.0,
            0.0,
        )
        .expect("spawn");
    forward(&mut world, "d", 0.5);
    until_stalled(&mut world, "d", 10_000);
    let x = x_of(&world, "d");
    assert!(x <= 2.0 - 0.16 && x > 2.0 - 0.16 - 1e-3, "stopped at {x}");
}

#[test]
fn a_map_cell_blocks_exactly_its_square() {
    use fleetsim_proto::geometry::Grid;
    // 20 × 20 cells of 0.1 m from (-1, -1); one occupied cell: column 15, row 10, the
    // square [0.5, 0.6] × [0.0, 0.1].
    let mut cells = vec![false; 400];
    cells[10 * 20 + 15] = true;
    let grid = Grid::from_cells([-1.0, -1.0, 0.0], 0.1, 20, &cells);
    assert_eq!(grid.cells(), cells);
    let r = 0.05;
    let disc_at = |id: &str, y: f64| {
        let mut s = robot(
            id,
            DriveSpec::Differential(diff_p()),
            Pose {
                x: -0.5,
                y,
                theta: 0.0,
            },
        );
        s.footprint = Some(Footprint::Circle {
            radius: r,
            offset: [0.0, 0.0],
        });
        s
    };
    for (y, blocked) in [(0.05, true), (0.14, true), (0.16, false), (-0.06, false)] {
        let mut world = World::new();
        world.set_geometry(&[], Some(&grid)).expect("map");
        world.spawn(vec![disc_at("d", y)], 0.0, 0.0).expect("spawn");
        forward(&mut world, "d", 0.5);
        for _ in 0..400 {
            world.step(DT);
        }
        let s = world.state("d").expect("robot");
        if blocked {
            // The disc meets the square's left edge (or its corner, off centre).
            let dy = (y - 0.05).abs() - 0.05;
            let reach = if dy > 0.0 {
                (r * r - dy * dy).sqrt()
            } else {
                r
            };
            let expect = 0.5 - reach;
            assert!(s.stalled && s.contacts == ["map"], "y = {y}: {s:?}");
            assert!(
                s.pose.x <= expect && s.pose.x > expect - 1e-3,
                "y = {y}: at {}, contact at {expect}",
                s.pose.x
            );
        } else {
            assert!(!s.stalled && s.pose.x > 1.0, "y = {y}: {s:?}");
        }
    }
    // Spawning on the cell is refused.
    let mut world = World::new();
    world.set_geometry(&[], Some(&grid)).expect("map");
    let mut on = disc_at("on", 0.05);
    on.pose.x = 0.55;
    let e = world.spawn(vec![on], 0.0, 0.0).expect_err("on the cell");
    assert_eq!(e.code, ErrorCode::Occupied);
}

/// A footprint that is narrow across a diagonal (a needle, 1.4 mm wide, its bounding box
/// 1 m square) driving at a wall along that diagonal, 0.5 m a step: its motion is sampled
/// at half its true width, so it stops at the wall instead of passing between samples.
#[test]
fn a_needle_footprint_does_not_pass_a_wall_between_samples() {
    let mut world = World::new();
    world
        .set_obstacles(&[wall("diag", [1.75, -0.5], [2.75, 0.5])])
        .expect("obstacles");
    let mut spec = disc("n", 0.0, 0.0, 0.0);
    spec.footprint = Some(Footprint::Polygon {
        points: vec![[-0.5, -0.5], [0.5, 0.5], [0.501, 0.499]],
    });
    world.spawn(vec![spec], 0.0, 0.0).expect("spawn");
    forward(&mut world, "n", 1.0);
    for _ in 0..10 {
        world.step(0.5);
    }
    let s = world.state("n").expect("n");
    // The needle lies on the wall's line when the robot is at x = 2.25.
    assert!(s.stalled && s.contacts == ["diag"], "{s:?}");
    assert!(
        s.pose.x < 2.25 && s.pose.x > 2.24,
        "stopped at {}",
        s.pose.x
    );
}

/// A robot a wall stops early in its step (10 m a step, stopped after 1 m) still meets a
/// small robot standing in its path before the wall: its motion against that robot is
/// sampled at half the smaller footprint over the part of the step it moved, not spread
/// over the whole step.
#[test]
fn a_robot_stopped_early_by_a_wall_still_meets_a_robot_in_between() {
    let small = |id: &str, x: f64| {
        let mut s = disc(id, x, 0.0, 0.0);
        s.footprint = Some(Footprint::Circle {
            radius: 0.05,
            offset: [0.0, 0.0],
        });
        s
    };
    let mut world = World::new();
    world
        .set_obstacles(&[wall("east", [1.0, -5.0], [1.0, 5.0])])
        .expect("obstacles");
    world
        .spawn(vec![small("k", 0.0), small("l", 0.3)], 0.0, 0.0)
        .expect("spawn");
    forward(&mut world, "k", 1.0);
    world.step(10.0);
    let (sk, sl) = (world.state("k").expect("k"), world.state("l").expect("l"));
    assert!(
        sk.pose.x < 0.2 && sk.pose.x > 0.199,
        "k stopped at {} (touching l at 0.2)",
        sk.pose.x
    );
    assert_eq!(sk.contacts, ["l"]);
    assert!(sl.stalled && sl.contacts == ["k"], "{sl:?}");
}

/// A footprint far larger than the placement hash's cells (a 400 m disc: some 500,000
/// cells) is kept apart from the hash, and still blocks: a robot spawned inside it, and
/// another such disc over it, are refused as `occupied`, naming it.
#[test]
fn a_huge_footprint_is_placed_and_blocks() {
    let mut world = World::new();
    world.set_collisions(Some(Collisions::Stop));
    let huge = |id: &str, x: f64| {
        let mut s = disc(id, x, 0.0, 0.0);
        s.footprint = Some(Footprint::Circle {
            radius: 400.0,
            offset: [0.0, 0.0],
        });
        s
    };
    world
        .spawn(vec![huge("big", 0.0)], 0.0, 0.0)
        .expect("a huge robot");
    for spec in [disc("inside", 100.0, 50.0, 0.0), huge("other", 700.0)] {
        let e = world.spawn(vec![spec], 0.0, 0.0).expect_err("occupied");
        assert_eq!(e.code, ErrorCode::Occupied, "{e}");
        assert!(e.message.contains("\"big\""), "{e}");
    }
    world
        .spawn(vec![disc("outside", 500.0, 0.0, 0.0)], 0.0, 0.0)
        .expect("free beyond it");
}

#[test]
fn a_contact_carries_the_time_of_the_step_that_made_it() {
    // Two worlds alike, one stepped step by step and one by a single call of many steps
    // (as a lockstep request steps): in both, the contact's time is the end of the step
    // that stopped the robot, not the time it was taken at.
    let make = || {
        let mut w = World::new();
        w.set_obstacles(&[wall("east", [2.0, -3.0], [2.0, 3.0])])
            .expect("obstacles");
        w.spawn(vec![disc("d", 0.0, 0.0, 0.0)], 0.0, 0.0)
            .expect("spawn");
        w.command(
            "d",
            &Command::Wheels {
                left: 0.5,
                right: 0.5,
            },
            0.0,
        )
        .expect("command");
        w
    };
    let mut single = make();
    until_stalled(&mut single, "d", 1000);
    let at = single.time();
    let (c, _) = single.take_contacts();
    assert_eq!(c.len(), 1, "{c:?}");
    assert_eq!(
        (c[0].robot.as_str(), c[0].time.to_bits()),
        ("d", at.to_bits())
    );
    let mut many = make();
    many.step_many(DT, 1000);
    assert!(many.time() > at + 5.0);
    let (c, _) = many.take_contacts();
    assert_eq!(c.len(), 1, "{c:?}");
    assert_eq!(c[0].time.to_bits(), at.to_bits(), "{c:?}");
    assert_eq!(c[0].touching, ["east"]);
}

/// Another server's robot as its frames show it: robot `b` with a disc footprint of
/// radius [`R`] at (x, 0).
fn foreign_at(
    x: f64,
) -> Vec<(
    String,
    nalgebra::Isometry2<f64>,
    std::sync::Arc<fleetsim_sim::collide::shape::Shape>,
)> {
    let shape = fleetsim_sim::collide::shape::Shape::circle(nalgebra::Point2::origin(), R);
    vec![(
        "b".to_string(),
        nalgebra::Isometry2::translation(x, 0.0),
        std::sync::Arc::new(shape),
    )]
}

#[test]
fn another_servers_robot_is_met_on_its_way_from_one_frame_to_the_next() {
    // A frame that carries it past a standing robot (1.5 m in one publish period), and
    // frames that bring it into one in small moves: either way the standing robot meets
    // it, stalls and names it, as it would a robot of its own world.
    for moves in [
        vec![2.0, -1.0],
        (0..40).map(|k| 2.0 - 0.05 * f64::from(k)).collect(),
    ] {
        let mut w = World::new();
        w.set_collisions(Some(Collisions::Stop));
        w.spawn(vec![disc("a", 0.0, 0.0, 0.0)], 0.0, 0.0)
            .expect("spawn");
        for x in &moves {
            w.set_foreign(foreign_at(*x));
            w.step(DT);
        }
        let s = w.state("a").expect("a");
        assert!(s.stalled && s.contacts == ["b"], "{moves:?}: {s:?}");
        let (c, _) = w.take_contacts();
        assert_eq!(c.len(), 1, "{c:?}");
    }
    // Two frames before a step (the first carried it past): the step takes both moves.
    let mut w = World::new();
    w.set_collisions(Some(Collisions::Stop));
    w.spawn(vec![disc("a", 0.0, 0.0, 0.0)], 0.0, 0.0)
        .expect("spawn");
    w.set_foreign(foreign_at(2.0));
    w.step(DT);
    w.set_foreign(foreign_at(-1.0));
    w.set_foreign(foreign_at(-2.0));
    w.step(DT);
    let s = w.state("a").expect("a");
    assert!(s.stalled && s.contacts == ["b"], "{s:?}");
    // A move longer than FOREIGN_JUMP is a jump, not a motion: nothing on the way.
    let mut w = World::new();
    w.set_collisions(Some(Collisions::Stop));
    w.spawn(vec![disc("a", 0.0, 0.0, 0.0)], 0.0, 0.0)
        .expect("spawn");
    for x in [6.0, -6.0] {
        w.set_foreign(foreign_at(x));
        w.step(DT);
    }
    assert!(!w.state("a").expect("a").stalled);
}
