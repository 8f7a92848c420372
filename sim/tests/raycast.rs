//! Ray casting against closed forms (the range sensor's core, issue 15): a wall at
//! distance d is met at d / cos φ, a disc at its analytic chord distance, a map cell at
//! its edge; nearer obstacles occlude farther ones; a ray from inside meets at 0.

use fleetsim_proto::geometry::{Grid, Obstacle};
use fleetsim_sim::collide::shape::{ray, Shape};
use fleetsim_sim::collide::Static;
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
