//! Body outlines, wheels and heading arrows of each drive type, in the world frame.

use fleetsim_proto::spec::DriveSpec;
use fleetsim_proto::{DriveKind, DriveState, RobotState};
use nalgebra::{Isometry2, Point2};
use std::f64::consts::TAU;

/// An RGB colour per drive type.
pub fn color(kind: DriveKind) -> [u8; 3] {
    match kind {
        DriveKind::Differential => [66, 133, 244],
        DriveKind::DiffDynamics => [0, 172, 193],
        DriveKind::Synchronous => [171, 71, 188],
        DriveKind::Tricycle => [251, 140, 0],
        DriveKind::Ackermann => [229, 57, 53],
        DriveKind::Omni3 => [67, 160, 71],
        DriveKind::Mecanum => [192, 202, 51],
    }
}

/// What to draw for one robot, in the world frame.
#[derive(Debug, Clone, Default)]
pub struct Shape {
    /// Closed outline of the body.
    pub outline: Vec<[f32; 2]>,
    /// Wheels, each a segment along its rolling direction.
    pub wheels: Vec<[[f32; 2]; 2]>,
    /// Heading arrow: origin and vector.
    pub arrow: ([f32; 2], [f32; 2]),
}

/// A body-frame polyline.
type Polyline = Vec<(f64, f64)>;
/// A body-frame wheel segment.
type Segment = [(f64, f64); 2];

fn rect(hx: f64, hy: f64, cx: f64) -> Polyline {
    vec![
        (cx - hx, -hy),
        (cx + hx, -hy),
        (cx + hx, hy),
        (cx - hx, hy),
        (cx - hx, -hy),
    ]
}

fn circle(r: f64) -> Polyline {
    (0..=24)
        .map(|i| {
            let a = TAU * f64::from(i) / 24.0;
            (r * a.cos(), r * a.sin())
        })
        .collect()
}

/// A wheel of radius `r` at (x, y) in the body frame, turned by `angle`.
fn wheel(x: f64, y: f64, r: f64, angle: f64) -> Segment {
    let (s, c) = angle.sin_cos();
    [(x - r * c, y - r * s), (x + r * c, y + r * s)]
}

/// The shape of robot `state` of drive `spec`.
pub fn shape(spec: &DriveSpec, state: &RobotState) -> Shape {
    let (outline, wheels, length): (Polyline, Vec<Segment>, f64) = match (spec, &state.drive) {
        (DriveSpec::Differential(p), _) => {
            let (d, r) = (p.wheel_separation, p.wheel_radius);
            (
                rect(0.4 * d, 0.5 * d, 0.0),
                vec![wheel(0.0, d / 2.0, r, 0.0), wheel(0.0, -d / 2.0, r, 0.0)],
                0.5 * d,
            )
        }
        (DriveSpec::DiffDynamics(p), _) => {
            let (d, r) = (p.wheel_separation, p.wheel_radius);
            (
                rect(0.4 * d, 0.5 * d, 0.0),
                vec![wheel(0.0, d / 2.0, r, 0.0), wheel(0.0, -d / 2.0, r, 0.0)],
                0.5 * d,
            )
        }
        (DriveSpec::Synchronous(p), _) => {
            let r = (4.0 * p.wheel_radius).max(0.15);
            let w = (0..3)
                .map(|i| {
                    let a = TAU * f64::from(i) / 3.0;
                    wheel(0.6 * r * a.cos(), 0.6 * r * a.sin(), p.wheel_radius, 0.0)
                })
                .collect();
            (circle(r), w, r)
        }
        (DriveSpec::Tricycle(p), DriveState::Tricycle { steer, .. }) => {
            let (d, r) = (p.wheelbase, p.wheel_radius);
            let hw = 0.35 * d;
            (
                vec![
                    (-0.1 * d, -hw),
                    (-0.1 * d, hw),
                    (1.1 * d, 0.0),
                    (-0.1 * d, -hw),
                ],
                vec![
                    wheel(0.0, hw, r, 0.0),
                    wheel(0.0, -hw, r, 0.0),
                    wheel(d, 0.0, r, *steer),
                ],
                1.1 * d,
            )
        }
        (DriveSpec::Ackermann(p), DriveState::Ackermann { wheel_steer, .. }) => {
            let (d, t, r) = (p.wheelbase, p.track, p.wheel_radius);
            (
                rect(0.6 * d, 0.6 * t, 0.5 * d),
                vec![
                    wheel(0.0, t / 2.0, r, 0.0),
                    wheel(0.0, -t / 2.0, r, 0.0),
                    wheel(d, t / 2.0, r, wheel_steer[0]),
                    wheel(d, -t / 2.0, r, wheel_steer[1]),
                ],
                1.1 * d,
            )
        }
        (DriveSpec::Omni3(p), _) => {
            let big = p.base_radius;
            let w = (0..3)
                .map(|i| {
                    // wheel i at angle 2πi/3, rolling tangentially (Holland's layout)
                    let a = TAU * f64::from(i) / 3.0;
                    wheel(
                        big * a.cos(),
                        big * a.sin(),
                        p.wheel_radius.max(0.02),
                        a + TAU / 4.0,
                    )
                })
                .collect();
            (circle(1.1 * big), w, 1.1 * big)
        }
        (DriveSpec::Mecanum(p), _) => {
            let (lx, ly, r) = (p.half_length, p.half_width, p.wheel_radius);
            (
                rect(lx + r, ly, 0.0),
                vec![
                    wheel(lx, ly, r, 0.0),
                    wheel(lx, -ly, r, 0.0),
                    wheel(-lx, ly, r, 0.0),
                    wheel(-lx, -ly, r, 0.0),
                ],
                lx + r,
            )
        }
        // A state of another drive type than its spec: draw a plain marker.
        _ => (circle(0.1), Vec::new(), 0.1),
    };
    let iso: Isometry2<f64> = state.pose.to_isometry();
    let world = |(x, y): (f64, f64)| {
        let p = iso * Point2::new(x, y);
        [p.x as f32, p.y as f32]
    };
    let heading = iso.rotation * nalgebra::Vector2::new(length * 1.3, 0.0);
    Shape {
        outline: outline.into_iter().map(world).collect(),
        wheels: wheels
            .into_iter()
            .map(|[a, b]| [world(a), world(b)])
            .collect(),
        arrow: (world((0.0, 0.0)), [heading.x as f32, heading.y as f32]),
    }
}
