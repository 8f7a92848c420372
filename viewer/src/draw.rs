//! A robot's body outline, wheels and heading arrow in the world frame, and a colour
//! per drive type. The shapes come from each drive model ([`fleetsim_sim::DriveModel::body`]).

use fleetsim_proto::spec::DriveSpec;
use fleetsim_proto::{DriveKind, RobotState};
use fleetsim_sim::{Body, Model};
use nalgebra::{Isometry2, Point2};

/// Distinct colours, one per drive type in registry order (repeating past the last).
const PALETTE: [[u8; 3]; 8] = [
    [66, 133, 244],
    [0, 172, 193],
    [171, 71, 188],
    [251, 140, 0],
    [229, 57, 53],
    [67, 160, 71],
    [192, 202, 51],
    [121, 85, 72],
];

/// An RGB colour per drive type.
pub fn color(kind: DriveKind) -> [u8; 3] {
    PALETTE[kind.index() % PALETTE.len()]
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

/// The shape of robot `state` of drive `spec`: its model's body, placed at its pose (a
/// plain marker for a spec no model accepts).
pub fn shape(spec: &DriveSpec, state: &RobotState) -> Shape {
    let body = Model::new(spec).map_or_else(
        |_| Body {
            outline: fleetsim_sim::drive::body::circle(0.1),
            wheels: Vec::new(),
            length: 0.1,
        },
        |m| m.body(&state.drive),
    );
    let iso: Isometry2<f64> = state.pose.to_isometry();
    let world = |(x, y): (f64, f64)| {
        let p = iso * Point2::new(x, y);
        [p.x as f32, p.y as f32]
    };
    let heading = iso.rotation * nalgebra::Vector2::new(body.length * 1.3, 0.0);
    Shape {
        outline: body.outline.into_iter().map(world).collect(),
        wheels: body
            .wheels
            .iter()
            .map(|w| {
                let [a, b] = w.segment();
                [world(a), world(b)]
            })
            .collect(),
        arrow: (world((0.0, 0.0)), [heading.x as f32, heading.y as f32]),
    }
}

/// An obstacle's outline in the world frame, as one line strip (closed for polygons,
/// boxes and circles; a circle as a 32-gon).
pub fn obstacle(o: &fleetsim_proto::geometry::Obstacle) -> Vec<[f32; 2]> {
    use fleetsim_proto::geometry::Obstacle;
    let f = |p: &[f64; 2]| [p[0] as f32, p[1] as f32];
    let closed = |mut v: Vec<[f32; 2]>| {
        if let Some(first) = v.first().copied() {
            v.push(first);
        }
        v
    };
    match o {
        Obstacle::Segment { a, b, .. } => vec![f(a), f(b)],
        Obstacle::Polyline { points, .. } => points.iter().map(f).collect(),
        Obstacle::Polygon { points, .. } => closed(points.iter().map(f).collect()),
        Obstacle::Circle { center, radius, .. } => closed(
            (0..32)
                .map(|i| {
                    let a = std::f64::consts::TAU * f64::from(i) / 32.0;
                    f(&[center[0] + radius * a.cos(), center[1] + radius * a.sin()])
                })
                .collect(),
        ),
        Obstacle::Box {
            center,
            size,
            heading,
            ..
        } => {
            let (s, c) = heading.sin_cos();
            let (hx, hy) = (size[0] / 2.0, size[1] / 2.0);
            closed(
                [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)]
                    .iter()
                    .map(|&(x, y)| f(&[center[0] + c * x - s * y, center[1] + s * x + c * y]))
                    .collect(),
            )
        }
    }
}

/// An occupancy grid's occupied cells as closed outlines in the world frame, one per run
/// of occupied cells in a row.
pub fn grid(g: &fleetsim_proto::geometry::Grid) -> Vec<Vec<[f32; 2]>> {
    let (s, c) = g.origin[2].sin_cos();
    let world = |x: f64, y: f64| {
        [
            (g.origin[0] + c * x - s * y) as f32,
            (g.origin[1] + s * x + c * y) as f32,
        ]
    };
    let r = g.resolution;
    let mut out = Vec::new();
    let mut at = 0u64;
    for (k, &n) in g.runs.iter().enumerate() {
        let mut left = u64::from(n);
        while k % 2 == 1 && left > 0 {
            // A run may continue onto the next rows: split it at the row ends.
            let (row, col) = (at / u64::from(g.width), at % u64::from(g.width));
            let take = left.min(u64::from(g.width) - col);
            let (x0, x1) = (col as f64 * r, (col + take) as f64 * r);
            let (y0, y1) = (row as f64 * r, (row + 1) as f64 * r);
            out.push(vec![
                world(x0, y0),
                world(x1, y0),
                world(x1, y1),
                world(x0, y1),
                world(x0, y0),
            ]);
            at += take;
            left -= take;
        }
        at += left;
    }
    out
}

/// Where a scan's beams returned, in the world frame: one point per finite range (no
/// return and too near draw nothing).
pub fn scan_hits(scan: &fleetsim_proto::sensor::LaserScan) -> Vec<[f32; 2]> {
    let sensor = scan.pose.to_isometry();
    scan.ranges
        .iter()
        .enumerate()
        .filter(|(_, r)| r.is_finite() && **r >= 0.0)
        .map(|(k, &r)| {
            let a = scan.angle_min + k as f64 * scan.angle_increment;
            let r = f64::from(r);
            let p = sensor * Point2::new(r * a.cos(), r * a.sin());
            [p.x as f32, p.y as f32]
        })
        .collect()
}
