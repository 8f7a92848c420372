//! A world's static geometry (obstacles), robot footprints and the contact setting, as
//! written in a fleet config and sent on the wire.

use crate::limits::{self, COORDINATE};
use crate::spec::validate_id;
use crate::{ErrorCode, ProtoError};
use serde::{Deserialize, Serialize};

/// A point `[x, y]` (m, world frame).
pub type Point = [f64; 2];

/// One static obstacle (`[[obstacle]]` in a fleet config).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum Obstacle {
    /// A wall from `a` to `b`.
    Segment {
        #[serde(default, skip_serializing_if = "Option::is_none")]
        id: Option<String>,
        a: Point,
        b: Point,
    },
    /// Walls through `points` in order (open).
    Polyline {
        #[serde(default, skip_serializing_if = "Option::is_none")]
        id: Option<String>,
        points: Vec<Point>,
    },
    /// A closed outline through `points` (the last joins the first); solid.
    Polygon {
        #[serde(default, skip_serializing_if = "Option::is_none")]
        id: Option<String>,
        points: Vec<Point>,
    },
    /// A solid disc.
    Circle {
        #[serde(default, skip_serializing_if = "Option::is_none")]
        id: Option<String>,
        center: Point,
        radius: f64,
    },
    /// A solid rectangle: `size` = [length along its heading, width], turned by
    /// `heading` (rad) about its centre.
    Box {
        #[serde(default, skip_serializing_if = "Option::is_none")]
        id: Option<String>,
        center: Point,
        size: [f64; 2],
        #[serde(default)]
        heading: f64,
    },
}

/// Most points in one polyline or polygon.
pub const OBSTACLE_POINTS: usize = 100_000;
/// Most obstacles in one world.
pub const OBSTACLES: usize = 1_000_000;
/// Shortest segment or polygon edge (m): shorter ones are errors, not walls.
pub const MIN_EDGE: f64 = 1e-6;

impl Obstacle {
    pub fn id(&self) -> Option<&str> {
        match self {
            Obstacle::Segment { id, .. }
            | Obstacle::Polyline { id, .. }
            | Obstacle::Polygon { id, .. }
            | Obstacle::Circle { id, .. }
            | Obstacle::Box { id, .. } => id.as_deref(),
        }
    }

    /// Finite coordinates within ±10⁶ m, edges of at least [`MIN_EDGE`], ≥ 2 points for
    /// a polyline and ≥ 3 for a polygon, positive radius and sizes, a valid id.
    pub fn validate(&self) -> Result<(), ProtoError> {
        if let Some(id) = self.id() {
            validate_id(id).map_err(|e| e.at("id"))?;
        }
        match self {
            Obstacle::Segment { a, b, .. } => {
                point("a", a)?;
                point("b", b)?;
                edge("b", a, b)
            }
            Obstacle::Polyline { points, .. } => points_ok("points", points, 2),
            Obstacle::Polygon { points, .. } => {
                points_ok("points", points, 3)?;
                let (first, last) = (points[0], points[points.len() - 1]);
                if first == last {
                    return Ok(()); // closed explicitly: the zero edge is the closing one
                }
                edge("points", &last, &first)
            }
            Obstacle::Circle { center, radius, .. } => {
                point("center", center)?;
                limits::between("radius", *radius, (MIN_EDGE, COORDINATE))
            }
            Obstacle::Box {
                center,
                size,
                heading,
                ..
            } => {
                point("center", center)?;
                limits::between("size", size[0], (MIN_EDGE, COORDINATE))?;
                limits::between("size", size[1], (MIN_EDGE, COORDINATE))?;
                limits::between("heading", *heading, (-limits::HEADING, limits::HEADING))
            }
        }
    }
}

fn point(field: &str, p: &Point) -> Result<(), ProtoError> {
    for v in p {
        limits::between(field, *v, (-COORDINATE, COORDINATE))?;
    }
    Ok(())
}

fn edge(field: &str, a: &Point, b: &Point) -> Result<(), ProtoError> {
    let len = (b[0] - a[0]).hypot(b[1] - a[1]);
    if len < MIN_EDGE {
        return Err(ProtoError::new(
            ErrorCode::OutOfRange,
            format!(
                "{field}: an edge of {len} m from {a:?} to {b:?}; edges are at least {MIN_EDGE} m"
            ),
        ));
    }
    Ok(())
}

fn points_ok(field: &str, points: &[Point], least: usize) -> Result<(), ProtoError> {
    if points.len() < least {
        return Err(ProtoError::new(
            ErrorCode::OutOfRange,
            format!("{field}: {} points; at least {least}", points.len()),
        ));
    }
    limits::count(field, points.len(), OBSTACLE_POINTS)?;
    for p in points {
        point(field, p)?;
    }
    for w in points.windows(2) {
        edge(field, &w[0], &w[1])?;
    }
    Ok(())
}

/// A robot's footprint in its body frame (`footprint = { … }` in a spec).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum Footprint {
    /// A disc of `radius` centred at `offset` (body frame, default the origin).
    Circle {
        radius: f64,
        #[serde(default)]
        offset: Point,
    },
    /// A rectangle `length` (along x) by `width`, centred at `offset`.
    Box {
        length: f64,
        width: f64,
        #[serde(default)]
        offset: Point,
    },
    /// A convex polygon (its convex hull is used), body frame.
    Polygon { points: Vec<Point> },
}

/// Most points of a polygon footprint.
pub const FOOTPRINT_POINTS: usize = 64;

impl Footprint {
    /// Sizes within the drive length range (1 mm – 1 km), offsets and points within
    /// ±1 km, 3 to [`FOOTPRINT_POINTS`] points.
    pub fn validate(&self) -> Result<(), ProtoError> {
        let near = |field: &str, p: &Point| -> Result<(), ProtoError> {
            for v in p {
                limits::between(field, *v, (-limits::LENGTH.1, limits::LENGTH.1))?;
            }
            Ok(())
        };
        match self {
            Footprint::Circle { radius, offset } => {
                limits::between("footprint.radius", *radius, limits::LENGTH)?;
                near("footprint.offset", offset)
            }
            Footprint::Box {
                length,
                width,
                offset,
            } => {
                limits::between("footprint.length", *length, limits::LENGTH)?;
                limits::between("footprint.width", *width, limits::LENGTH)?;
                near("footprint.offset", offset)
            }
            Footprint::Polygon { points } => {
                if points.len() < 3 {
                    return Err(ProtoError::new(
                        ErrorCode::OutOfRange,
                        format!("footprint.points: {} points; at least 3", points.len()),
                    ));
                }
                limits::count("footprint.points", points.len(), FOOTPRINT_POINTS)?;
                points.iter().try_for_each(|p| near("footprint.points", p))
            }
        }
    }
}

/// What happens when robots meet obstacles or each other.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, strum::IntoStaticStr,
)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
pub enum Collisions {
    /// Robots pass through everything.
    #[default]
    Off,
    /// A robot stops at first contact (PROTOCOL.md §4, "Contact").
    Stop,
}
