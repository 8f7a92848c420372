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

/// The name the occupancy grid goes by in contacts and events.
pub const MAP_NAME: &str = "map";

/// Each obstacle's name, by its place: its id, or `obstacle-<n>` (`n` its place, from
/// 0); then [`MAP_NAME`] for the occupancy grid if the world has one (`map`). Names are
/// unique (contacts and events name what a robot touches by them): an obstacle whose
/// name an earlier obstacle or the grid has is a `duplicate_id` error, with its place
/// (from 0).
pub fn obstacle_names(
    obstacles: &[Obstacle],
    map: bool,
) -> Result<Vec<String>, (usize, ProtoError)> {
    let mut names: Vec<String> = obstacles
        .iter()
        .enumerate()
        .map(|(n, o)| o.id().map_or_else(|| format!("obstacle-{n}"), String::from))
        .collect();
    let mut first = std::collections::HashMap::with_capacity(names.len() + 1);
    if map {
        first.insert(MAP_NAME, None);
    }
    for (n, name) in names.iter().enumerate() {
        if let Some(earlier) = first.insert(name.as_str(), Some(n)) {
            let by = earlier.map_or("the occupancy grid".to_string(), |k| {
                format!("obstacle #{}", k + 1)
            });
            return Err((
                n,
                ProtoError::new(
                    ErrorCode::DuplicateId,
                    format!("the name {:?} is taken (by {by})", limits::echo(name)),
                ),
            ));
        }
    }
    if map {
        names.push(MAP_NAME.to_string());
    }
    Ok(names)
}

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
                spread("points", points)?;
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

/// The convex hull of `points`, counter-clockwise from the lowest-leftmost point
/// (Andrew's monotone chain; duplicates and points on an edge dropped). Fewer than three
/// distinct points come back sorted, without a hull.
pub fn convex_hull(points: &[Point]) -> Vec<Point> {
    let mut p: Vec<Point> = points.to_vec();
    p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let cross = |o: &Point, a: &Point, b: &Point| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut hull: Vec<Point> = Vec::with_capacity(2 * p.len());
    for q in &p {
        while hull.len() >= 2 && cross(&hull[hull.len() - 2], &hull[hull.len() - 1], q) <= 0.0 {
            hull.pop();
        }
        hull.push(*q);
    }
    let lower = hull.len() + 1;
    for q in p.iter().rev().skip(1) {
        while hull.len() >= lower && cross(&hull[hull.len() - 2], &hull[hull.len() - 1], q) <= 0.0 {
            hull.pop();
        }
        hull.push(*q);
    }
    hull.pop();
    hull
}

/// The smallest width of a convex polygon (`hull`, its corners in order): the least,
/// over its edges, of the farthest corner from the edge's line (a convex set is
/// narrowest across one of its edges). 0 for fewer than three corners.
pub fn width(hull: &[Point]) -> f64 {
    let n = hull.len();
    if n < 3 {
        return 0.0;
    }
    (0..n)
        .map(|i| {
            let (a, b) = (hull[i], hull[(i + 1) % n]);
            let e = [b[0] - a[0], b[1] - a[1]];
            let len = e[0].hypot(e[1]);
            hull.iter()
                .map(|p| (e[0] * (p[1] - a[1]) - e[1] * (p[0] - a[0])).abs() / len)
                .fold(0.0, f64::max)
        })
        .fold(f64::INFINITY, f64::min)
}

/// A polygon's points must not all lie on one line (within [`MIN_EDGE`]): a polygon
/// encloses an area. The line runs from the first point to the point farthest from it.
fn spread(field: &str, points: &[Point]) -> Result<(), ProtoError> {
    let o = points[0];
    let rel = |p: &Point| (p[0] - o[0], p[1] - o[1]);
    let far = points
        .iter()
        .map(rel)
        .max_by(|a, b| a.0.hypot(a.1).total_cmp(&b.0.hypot(b.1)))
        .unwrap_or((0.0, 0.0));
    let len = far.0.hypot(far.1);
    let off = points
        .iter()
        .map(|p| {
            let (x, y) = rel(p);
            (far.0 * y - far.1 * x).abs() / len.max(f64::MIN_POSITIVE)
        })
        .fold(0.0, f64::max);
    if off < MIN_EDGE {
        return Err(ProtoError::new(
            ErrorCode::OutOfRange,
            format!("{field}: the points lie on one line; a polygon encloses an area"),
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

/// An occupancy grid (a ROS map_server map): `width` × `height` square cells of
/// `resolution` metres, the lower-left cell's corner at `origin` = [x, y, θ].
///
/// `runs` are the cells row by row from the bottom row up, each row left to right, as
/// run lengths that alternate free and occupied, starting with free (a grid whose
/// first cell is occupied starts with a run of 0). Unknown cells count as free.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Grid {
    pub origin: [f64; 3],
    pub resolution: f64,
    pub width: u32,
    pub height: u32,
    pub runs: Vec<u32>,
}

/// Most cells of a grid (4096 × 4096).
pub const GRID_CELLS: u64 = 4096 * 4096;

impl Grid {
    /// A grid from its cells, row by row from the bottom (`true`: occupied).
    pub fn from_cells(origin: [f64; 3], resolution: f64, width: u32, cells: &[bool]) -> Grid {
        let mut runs = Vec::new();
        let mut current = false;
        let mut n = 0u32;
        for &c in cells {
            if c != current {
                runs.push(n);
                n = 0;
                current = c;
            }
            n += 1;
        }
        runs.push(n);
        Grid {
            origin,
            resolution,
            width,
            height: if width == 0 {
                0
            } else {
                (cells.len() / width as usize) as u32
            },
            runs,
        }
    }

    /// The cells, row by row from the bottom (`true`: occupied).
    pub fn cells(&self) -> Vec<bool> {
        let mut out = Vec::with_capacity(self.width as usize * self.height as usize);
        for (k, &n) in self.runs.iter().enumerate() {
            out.extend(std::iter::repeat_n(k % 2 == 1, n as usize));
        }
        out
    }

    /// Finite origin within ±10⁶ m, resolution 10⁻⁶ – 10³ m, at most [`GRID_CELLS`]
    /// cells, runs that add up to width × height.
    pub fn validate(&self) -> Result<(), ProtoError> {
        point("map.origin", &[self.origin[0], self.origin[1]])?;
        limits::between(
            "map.origin",
            self.origin[2],
            (-limits::HEADING, limits::HEADING),
        )?;
        limits::between("map.resolution", self.resolution, (MIN_EDGE, 1e3))?;
        let cells = u64::from(self.width) * u64::from(self.height);
        if cells == 0 || cells > GRID_CELLS {
            return Err(ProtoError::new(
                ErrorCode::TooLarge,
                format!(
                    "map: {} × {} cells; 1 to {GRID_CELLS}",
                    self.width, self.height
                ),
            ));
        }
        let total: u64 = self.runs.iter().map(|&n| u64::from(n)).sum();
        if total != cells {
            return Err(ProtoError::new(
                ErrorCode::Schema,
                format!("map: runs cover {total} cells of {cells}"),
            ));
        }
        Ok(())
    }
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
                points
                    .iter()
                    .try_for_each(|p| near("footprint.points", p))?;
                spread("footprint.points", points)?;
                // Contact samples a motion at half the footprint's width: one thinner
                // than the length floor could pass through a wall between samples.
                let w = width(&convex_hull(points));
                if w < limits::LENGTH.0 {
                    return Err(ProtoError::new(
                        ErrorCode::OutOfRange,
                        format!(
                            "footprint.points: the polygon is {w:.3e} m across where it is narrowest; at least {} m",
                            limits::LENGTH.0
                        ),
                    ));
                }
                Ok(())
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

impl Collisions {
    /// A world's setting: the one it names, else `stop` if it has obstacles.
    pub fn of_world(named: Option<Collisions>, has_obstacles: bool) -> Collisions {
        named.unwrap_or(if has_obstacles {
            Collisions::Stop
        } else {
            Collisions::Off
        })
    }

    /// Whether a robot with its own setting `own` (none: the world's `world`) takes part
    /// in contact.
    pub fn takes_part(own: Option<Collisions>, world: Collisions) -> bool {
        own.unwrap_or(world) == Collisions::Stop
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_polygons_width_is_across_its_narrowest() {
        // A unit square turned by 45°: 1 across (its bounding box is √2 wide).
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let square = convex_hull(&[[h, 0.0], [0.0, h], [-h, 0.0], [0.0, -h], [0.0, 0.0]]);
        assert_eq!(square.len(), 4, "the centre is inside");
        assert!((width(&square) - 1.0).abs() < 1e-12);
        // A triangle: its shortest altitude.
        let tri = convex_hull(&[[0.0, 0.0], [4.0, 0.0], [0.0, 3.0]]);
        assert!((width(&tri) - 2.4).abs() < 1e-12);
    }

    #[test]
    fn a_polygon_footprint_thinner_than_a_millimetre_is_refused() {
        let fp = |points: Vec<Point>| Footprint::Polygon { points }.validate();
        for thin in [
            vec![[0.0, 0.0], [2e-6, 0.0], [0.0, 2e-6]],
            vec![[0.0, -0.25], [2e-4, 0.0], [0.0, 0.25]],
            // A needle across the diagonal, 0.7 mm wide.
            vec![[-0.5, -0.5], [0.5, 0.5], [0.5005, 0.4995]],
        ] {
            let e = fp(thin.clone()).expect_err("too thin");
            assert_eq!(e.code, ErrorCode::OutOfRange, "{thin:?}");
            assert!(e.message.contains("narrowest"), "{e}");
        }
        fp(vec![[-0.5, -0.5], [0.5, 0.5], [0.501, 0.499]]).expect("1.4 mm across");
        fp(vec![[0.0, 0.0], [0.01, 0.0], [0.0, 0.01]]).expect("7 mm across");
    }
}
