//! Ray casting and lidar scans against closed forms (the range sensor's core, issue 15): a wall at
//! distance d is met at d / cos φ, a disc at its analytic chord distance, a map cell at
//! its edge; nearer obstacles occlude farther ones; a ray from inside meets at 0.

use fleetsim_proto::geometry::{Grid, Obstacle};
use fleetsim_proto::sensor::{LidarNoise, LidarSpec};
use fleetsim_sim::collide::shape::{ray, Shape};
use fleetsim_sim::collide::{Bodies, Static};
use fleetsim_sim::sense::scan;
use nalgebra::{Point2, Vector2};

fn dir(phi: f64) -> Vector2<f64> {
    Vector2::new(phi.cos(), phi.sin())
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

#[test]
fn a_wall_at_distance_d_is_met_at_d_over_cos_phi() {
    let d = 3.7;
    let st = Static::new(
        &[Obstacle::Segment {
            id: Some("east".into()),
            a: [d, -100.0],
            b: [d, 100.0],
        }],
        None,
    )
    .expect("walls");
    let o = Point2::new(0.0, 0.0);
    for k in -40..=40 {
        let phi = k as f64 * 0.03;
        let (t, owner) = st.cast(&o, &dir(phi), 1e3).expect("a hit");
        assert!(
            rel(t, d / phi.cos()) < 1e-9,
            "φ = {phi}: {t} vs {}",
            d / phi.cos()
        );
        assert_eq!(st.names()[owner as usize], "east");
    }
    // Away from the wall, and beyond `max`: nothing.
    assert!(st.cast(&o, &dir(std::f64::consts::PI), 1e3).is_none());
    assert!(st.cast(&o, &dir(0.0), d - 1e-6).is_none());
}

#[test]
fn a_disc_is_met_at_its_chord_distance() {
    let (cx, r) = (5.0, 1.3);
    let st = Static::new(
        &[Obstacle::Circle {
            id: None,
            center: [cx, 0.0],
            radius: r,
        }],
        None,
    )
    .expect("disc");
    let o = Point2::new(0.0, 0.0);
    for k in -10..=10 {
        let phi = k as f64 * 0.02;
        // |o + t·u − c|² = r²: t = cx·cos φ − √(r² − cx²·sin² φ).
        let s = r * r - (cx * phi.sin()).powi(2);
        let got = st.cast(&o, &dir(phi), 100.0).map(|h| h.0);
        if s < 0.0 {
            assert!(got.is_none(), "φ = {phi} misses the disc");
        } else {
            let want = cx * phi.cos() - s.sqrt();
            let t = got.expect("a hit");
            assert!(rel(t, want) < 1e-9, "φ = {phi}: {t} vs {want}");
        }
    }
}

#[test]
fn the_nearer_obstacle_occludes_and_an_inside_ray_meets_at_zero() {
    let st = Static::new(
        &[
            Obstacle::Segment {
                id: Some("far".into()),
                a: [10.0, -5.0],
                b: [10.0, 5.0],
            },
            Obstacle::Box {
                id: Some("near".into()),
                center: [4.0, 0.0],
                size: [1.0, 1.0],
                heading: 0.0,
            },
        ],
        None,
    )
    .expect("obstacles");
    let (t, owner) = st
        .cast(&Point2::new(0.0, 0.0), &dir(0.0), 100.0)
        .expect("a hit");
    assert!(rel(t, 3.5) < 1e-12, "{t}");
    assert_eq!(st.names()[owner as usize], "near");
    // A robot's footprint: a disc of 0.5 at (2, 0) occludes the box.
    let body = Shape::circle(Point2::new(2.0, 0.0), 0.5);
    let t = ray(&body, &Point2::new(0.0, 0.0), &dir(0.0)).expect("a hit");
    assert!(rel(t, 1.5) < 1e-12, "{t}");
    assert_eq!(ray(&body, &Point2::new(2.1, 0.0), &dir(0.0)), Some(0.0));
    // A square footprint turned 45° (a diamond): its near corner, at 3, is met exactly.
    let sq = Shape::hull(&[
        Point2::new(3.0, 0.0),
        Point2::new(4.0, 1.0),
        Point2::new(5.0, 0.0),
        Point2::new(4.0, -1.0),
    ]);
    let t = ray(&sq, &Point2::new(0.0, 0.0), &dir(0.0)).expect("a hit");
    assert!(rel(t, 3.0) < 1e-12, "{t}");
}

#[test]
fn a_map_cell_is_met_at_its_edge() {
    // 10 × 10 cells of 0.1 m at the origin, cell (6, 3) occupied.
    let mut cells = vec![false; 100];
    cells[3 * 10 + 6] = true;
    let grid = Grid::from_cells([0.0, 0.0, 0.0], 0.1, 10, &cells);
    let st = Static::new(&[], Some(&grid)).expect("a map");
    let (t, owner) = st
        .cast(&Point2::new(0.05, 0.35), &dir(0.0), 10.0)
        .expect("a hit");
    assert!((t - 0.55).abs() < 1e-12, "{t}");
    assert_eq!(st.names()[owner as usize], "map");
    // From outside the grid, along the same row.
    let (t, _) = st
        .cast(&Point2::new(-2.0, 0.35), &dir(0.0), 10.0)
        .expect("a hit");
    assert!((t - 2.6).abs() < 1e-12, "{t}");
    // A row with nothing in it.
    assert!(st.cast(&Point2::new(-2.0, 0.55), &dir(0.0), 10.0).is_none());
}

/// A ray along a grid line meets the occupied cells on both sides of it, as a box's edge
/// is met (touching counts): the cell below a horizontal line and left of a vertical one
/// too, not only the cells the walk starts in.
#[test]
fn a_ray_along_a_grid_line_meets_the_cells_on_both_sides() {
    // 10 × 10 cells of 0.5 m (lines exact in binary), cell (6, 3) occupied: x 3–3.5,
    // y 1.5–2.
    let mut cells = vec![false; 100];
    cells[3 * 10 + 6] = true;
    let grid = Grid::from_cells([0.0, 0.0, 0.0], 0.5, 10, &cells);
    let st = Static::new(&[], Some(&grid)).expect("a map");
    let up = Vector2::new(0.0, 1.0);
    for (origin, dir, want) in [
        // Along its top edge (the row above it is the walk's) and its bottom edge.
        (Point2::new(0.25, 2.0), dir(0.0), 2.75),
        (Point2::new(0.25, 1.5), dir(0.0), 2.75),
        // Along its left edge and its right edge (the column right of it is the walk's).
        (Point2::new(3.0, -1.0), up, 2.5),
        (Point2::new(3.5, -1.0), up, 2.5),
    ] {
        let (t, _) = st.cast(&origin, &dir, 10.0).expect("a hit");
        assert!((t - want).abs() < 1e-12, "from {origin:?}: {t}");
    }
    // The same at a map's usual 0.05 m, whose lines are not exact in binary: cell
    // (60, 30) occupied, x 3–3.05, y 1.5–1.55, met along each of its four edges.
    let mut cells = vec![false; 100 * 100];
    cells[30 * 100 + 60] = true;
    let grid = Grid::from_cells([0.0, 0.0, 0.0], 0.05, 100, &cells);
    let st = Static::new(&[], Some(&grid)).expect("a map");
    for (origin, dir, want) in [
        (Point2::new(0.025, 1.55), dir(0.0), 2.975),
        (Point2::new(0.025, 1.5), dir(0.0), 2.975),
        (Point2::new(3.0, 0.0), up, 1.5),
        (Point2::new(3.05, 0.0), up, 1.5),
    ] {
        let (t, _) = st.cast(&origin, &dir, 10.0).expect("a hit");
        assert!((t - want).abs() < 1e-9, "from {origin:?}: {t}");
    }
}

fn lidar(beams: u32, fov: f64) -> LidarSpec {
    LidarSpec {
        id: "front".into(),
        pose: [0.0, 0.0, 0.0],
        fov,
        beams,
        range_min: 0.1,
        range_max: 20.0,
        rate_hz: 10.0,
        noise: None,
    }
}

fn east_wall(d: f64) -> Static {
    Static::new(
        &[Obstacle::Segment {
            id: Some("east".into()),
            a: [d, -100.0],
            b: [d, 100.0],
        }],
        None,
    )
    .expect("a wall")
}

#[test]
fn a_scan_reads_d_over_cos_phi_from_its_mount_and_clamps_its_limits() {
    let d = 4.0;
    let st = east_wall(d);
    // Mounted 0.3 m ahead of the reference point, the robot at (−0.3, 0) facing +x.
    let mut spec = lidar(91, std::f64::consts::FRAC_PI_2);
    spec.pose = [0.3, 0.0, 0.0];
    let robot = nalgebra::Isometry2::new(Vector2::new(-0.3, 0.0), 0.0);
    let ranges = scan(&spec, &robot, Some(&st), None, 0);
    let (first, step) = spec.angles();
    assert_eq!(ranges.len(), 91);
    for (k, r) in ranges.iter().enumerate() {
        let phi = first + k as f64 * step;
        let want = (d / phi.cos()) as f32;
        assert_eq!(*r, want, "beam {k} at φ = {phi}");
    }
    // Beyond range_max: no return (+∞); nearer than range_min: −∞.
    let one_beam = |wall: f64| {
        let at = nalgebra::Isometry2::identity();
        scan(&lidar(1, 1.0), &at, Some(&east_wall(wall)), None, 0)
    };
    assert_eq!(one_beam(25.0), [f32::INFINITY]);
    assert_eq!(one_beam(0.05), [f32::NEG_INFINITY]);
}

#[test]
fn a_nearer_robot_occludes_the_wall() {
    let st = east_wall(10.0);
    // The robot's own footprint (owner 0) is not seen; the other's (owner 1) is.
    let bodies = Bodies::new(vec![
        (Shape::circle(Point2::new(0.0, 0.0), 0.3), 0),
        (Shape::circle(Point2::new(3.0, 0.0), 0.5), 1),
    ]);
    let ranges = scan(
        &lidar(3, 0.2),
        &nalgebra::Isometry2::identity(),
        Some(&st),
        Some((&bodies, 0)),
        0,
    );
    // At 3 m the disc of 0.5 spans ±0.167 rad: all three beams (−0.1, 0, 0.1) meet it at
    // the chord distance, short of the wall.
    for (k, r) in ranges.iter().enumerate() {
        let phi = -0.1 + k as f64 * 0.1;
        let s = 0.25 - (3.0 * f64::sin(phi)).powi(2);
        let want = 3.0 * phi.cos() - s.sqrt();
        assert!(
            (f64::from(*r) - want).abs() < 1e-6,
            "beam {k}: {r} vs {want}"
        );
    }
}

#[test]
fn scan_noise_has_the_configured_deviation_and_dropout_and_repeats_by_seed() {
    let d = 5.0;
    let st = east_wall(d);
    let mut spec = lidar(1, 1.0);
    spec.noise = Some(LidarNoise {
        std: 0.02,
        dropout: 0.1,
    });
    let pose = nalgebra::Isometry2::identity();
    let n = 20_000;
    let (mut sum, mut sq, mut kept) = (0.0, 0.0, 0usize);
    for seed in 0..n {
        let r = scan(&spec, &pose, Some(&st), None, seed)[0];
        if r.is_finite() {
            let e = f64::from(r) - d;
            sum += e;
            sq += e * e;
            kept += 1;
        }
    }
    let mean = sum / kept as f64;
    let sd = (sq / kept as f64 - mean * mean).sqrt();
    let lost = 1.0 - kept as f64 / n as f64;
    // Standard errors: mean 0.02/√18000 ≈ 1.5e-4; sd ≈ 1e-4; dropout ≈ 2.1e-3.
    assert!(mean.abs() < 1e-3, "mean error {mean}");
    assert!((sd - 0.02).abs() < 1e-3, "deviation {sd}");
    assert!((lost - 0.1).abs() < 0.01, "dropout {lost}");
    // The same seed, the same scan, bit for bit.
    let a = scan(
        &lidar(360, std::f64::consts::TAU),
        &pose,
        Some(&st),
        None,
        7,
    );
    let b = scan(
        &lidar(360, std::f64::consts::TAU),
        &pose,
        Some(&st),
        None,
        7,
    );
    assert_eq!(
        a.iter().map(|r| r.to_bits()).collect::<Vec<_>>(),
        b.iter().map(|r| r.to_bits()).collect::<Vec<_>>()
    );
}

#[test]
fn a_bad_lidar_spec_is_refused_by_field() {
    let ok = lidar(360, std::f64::consts::TAU);
    assert!(ok.validate().is_ok());
    let bad = |f: &dyn Fn(&mut LidarSpec), what: &str| {
        let mut s = ok.clone();
        f(&mut s);
        let e = s.validate().expect_err(what);
        assert!(e.to_string().contains(what), "{what}: {e}");
    };
    bad(&|s| s.beams = 0, "beams");
    bad(&|s| s.beams = 5000, "beams");
    bad(&|s| s.range_max = 0.05, "range_max");
    bad(&|s| s.range_max = f64::NAN, "range_max");
    bad(&|s| s.fov = 7.0, "fov");
    bad(&|s| s.rate_hz = 0.0, "rate_hz");
    bad(&|s| s.id = "a b".into(), "id");
    bad(
        &|s| {
            s.noise = Some(LidarNoise {
                std: 0.0,
                dropout: 1.5,
            })
        },
        "dropout",
    );
}

/// A scan sorts shapes into beams by angle; each beam must still get exactly what
/// casting it alone gets: the obstacle walk ([`Static::cast`]) and every other body.
#[test]
fn a_scan_equals_casting_each_beam_alone() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let mut obstacles = Vec::new();
    for i in 0..300 {
        let (x, y) = (rng.gen_range(-20.0..20.0), rng.gen_range(-20.0..20.0));
        if i % 5 == 0 {
            obstacles.push(Obstacle::Circle {
                id: None,
                center: [x, y],
                radius: rng.gen_range(0.1..1.0),
            });
        } else {
            let (len, a): (f64, f64) = (rng.gen_range(0.5..8.0), rng.gen_range(0.0..6.3));
            obstacles.push(Obstacle::Segment {
                id: None,
                a: [x, y],
                b: [x + len * a.cos(), y + len * a.sin()],
            });
        }
    }
    let st = Static::new(&obstacles, None).expect("obstacles");
    let bodies: Vec<(Shape, u32)> = (0..60)
        .map(|k| {
            let c = Point2::new(rng.gen_range(-15.0..15.0), rng.gen_range(-15.0..15.0));
            let shape = if k % 3 == 0 {
                Shape::circle(c, rng.gen_range(0.1..0.6))
            } else if k % 3 == 1 {
                // A rounded box: its edges moved out and a disc at each corner.
                let (hx, hy) = (rng.gen_range(0.05..0.3), rng.gen_range(0.05..0.3));
                let mut s = Shape::hull(&[
                    c + Vector2::new(-hx, -hy),
                    c + Vector2::new(hx, -hy),
                    c + Vector2::new(hx, hy),
                    c + Vector2::new(-hx, hy),
                ]);
                s.radius = rng.gen_range(0.02..0.2);
                s
            } else {
                let (hx, hy) = (rng.gen_range(0.1..0.5), rng.gen_range(0.1..0.5));
                Shape::hull(&[
                    c + Vector2::new(-hx, -hy),
                    c + Vector2::new(hx, -hy),
                    c + Vector2::new(hx, hy),
                    c + Vector2::new(-hx, hy),
                ])
            };
            (shape, k)
        })
        .collect();
    let set = Bodies::new(bodies.clone());
    let mut compared = 0;
    for trial in 0..120 {
        let own = trial % 60;
        // All round, three quarters, and a narrow fan of many beams (beams far finer
        // than the angle error of a scan's windows).
        let (beams, fov) = match trial % 3 {
            0 => (360, std::f64::consts::TAU),
            1 => (271, 1.5 * std::f64::consts::PI),
            _ => (500, 0.15),
        };
        let mut spec = lidar(beams, fov);
        spec.range_max = 15.0;
        spec.range_min = 0.05;
        spec.pose = [0.1, -0.05, 0.3];
        let pose = nalgebra::Isometry2::new(
            Vector2::new(rng.gen_range(-18.0..18.0), rng.gen_range(-18.0..18.0)),
            rng.gen_range(-3.2..3.2),
        );
        let got = scan(&spec, &pose, Some(&st), Some((&set, own)), 0);
        let sensor = pose * nalgebra::Isometry2::new(Vector2::new(0.1, -0.05), 0.3);
        let o = Point2::from(sensor.translation.vector);
        let (first, step) = spec.angles();
        for (k, r) in got.iter().enumerate() {
            let a = first + k as f64 * step;
            let d = sensor.rotation * Vector2::new(a.cos(), a.sin());
            let mut t = st
                .cast(&o, &d, spec.range_max)
                .map_or(f64::INFINITY, |h| h.0);
            for (s, owner) in &bodies {
                if *owner != own {
                    if let Some(u) = ray(s, &o, &d).filter(|u| *u <= spec.range_max) {
                        t = t.min(u);
                    }
                }
            }
            let want = if t > spec.range_max {
                f32::INFINITY
            } else if t < spec.range_min {
                f32::NEG_INFINITY
            } else {
                t as f32
            };
            assert_eq!(
                r.to_bits(),
                want.to_bits(),
                "trial {trial} beam {k}: {r} vs {want}"
            );
            compared += usize::from(want.is_finite());
        }
    }
    assert!(compared > 10_000, "{compared} returns compared");
}

/// A sensor inside a solid obstacle reads "too near" on every beam (its range 0, under
/// `range_min`): a box, a polygon and a disc alike, though boxes and polygons are cast by
/// their edges. Inside a polyline's loop is not inside anything.
#[test]
fn a_sensor_inside_a_solid_obstacle_reads_zero_on_every_beam() {
    let solid = |o: Obstacle| Static::new(&[o], None).expect("an obstacle");
    let boxed = solid(Obstacle::Box {
        id: None,
        center: [0.5, 0.0],
        size: [3.0, 2.4],
        heading: 0.3,
    });
    let polygon = solid(Obstacle::Polygon {
        id: None,
        points: vec![[-1.0, -1.0], [2.0, -1.5], [2.5, 2.0], [-1.2, 1.1]],
    });
    let disc = solid(Obstacle::Circle {
        id: None,
        center: [0.2, 0.1],
        radius: 1.5,
    });
    let ring = vec![
        [-1.0, -1.0],
        [2.0, -1.5],
        [2.5, 2.0],
        [-1.2, 1.1],
        [-1.0, -1.0],
    ];
    let hollow = solid(Obstacle::Polyline {
        id: None,
        points: ring,
    });
    let at = nalgebra::Isometry2::identity();
    let spec = lidar(36, std::f64::consts::TAU);
    // One larger than a solid is listed by cells: tested by its box.
    let hall = solid(Obstacle::Box {
        id: None,
        center: [300.0, -200.0],
        size: [2000.0, 1500.0],
        heading: 0.1,
    });
    for (what, st) in [
        ("box", &boxed),
        ("polygon", &polygon),
        ("disc", &disc),
        ("hall", &hall),
    ] {
        assert_eq!(
            st.cast(&Point2::origin(), &dir(1.0), 10.0),
            Some((0.0, 0)),
            "{what}"
        );
        let ranges = scan(&spec, &at, Some(st), None, 0);
        assert!(
            ranges.iter().all(|r| *r == f32::NEG_INFINITY),
            "{what}: {ranges:?}"
        );
        let mut touching = spec.clone();
        touching.range_min = 0.0;
        let ranges = scan(&touching, &at, Some(st), None, 0);
        assert!(ranges.iter().all(|r| *r == 0.0), "{what}: {ranges:?}");
        // Exactly 0 with noise too: no error, no dropout.
        touching.noise = Some(LidarNoise {
            std: 0.05,
            dropout: 0.3,
        });
        for seed in 0..5 {
            let ranges = scan(&touching, &at, Some(st), None, seed);
            assert!(ranges.iter().all(|r| *r == 0.0), "{what}: {ranges:?}");
        }
    }
    let ranges = scan(&spec, &at, Some(&hollow), None, 0);
    assert!(
        ranges.iter().all(|r| r.is_finite() && *r > 0.5),
        "{ranges:?}"
    );
}
