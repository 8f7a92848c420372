//! What a robot looks like in its body frame: an outline and its wheels, for viewers.

use std::f64::consts::TAU;

/// A wheel in the body frame: centre, radius and the direction it rolls in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelAt {
    pub x: f64,
    pub y: f64,
    pub radius: f64,
    /// Rolling direction (rad) from the body's x axis (a steering angle for steered wheels).
    pub angle: f64,
}

impl WheelAt {
    pub const fn new(x: f64, y: f64, radius: f64, angle: f64) -> Self {
        WheelAt {
            x,
            y,
            radius,
            angle,
        }
    }

    /// The wheel as a segment along its rolling direction, one radius either side.
    pub fn segment(&self) -> [(f64, f64); 2] {
        let (s, c) = self.angle.sin_cos();
        let (dx, dy) = (self.radius * c, self.radius * s);
        [(self.x - dx, self.y - dy), (self.x + dx, self.y + dy)]
    }
}

/// A robot's outline and wheels in its body frame (m).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Body {
    /// Closed outline (the last point repeats the first).
    pub outline: Vec<(f64, f64)>,
    pub wheels: Vec<WheelAt>,
    /// How far the body reaches forward of the reference point (for a heading arrow).
    pub length: f64,
}

/// A closed rectangle of half sizes `hx`, `hy`, centred at (`cx`, 0).
pub fn rect(hx: f64, hy: f64, cx: f64) -> Vec<(f64, f64)> {
    vec![
        (cx - hx, -hy),
        (cx + hx, -hy),
        (cx + hx, hy),
        (cx - hx, hy),
        (cx - hx, -hy),
    ]
}

/// A closed 24-gon of radius `r` about the origin.
pub fn circle(r: f64) -> Vec<(f64, f64)> {
    (0..=24)
        .map(|i| {
            let a = TAU * f64::from(i) / 24.0;
            (r * a.cos(), r * a.sin())
        })
        .collect()
}

/// Two wheels of radius `r` on one axle of track `d` at x = 0 (a differential drive's).
pub fn axle(d: f64, r: f64) -> Vec<WheelAt> {
    vec![
        WheelAt::new(0.0, d / 2.0, r, 0.0),
        WheelAt::new(0.0, -d / 2.0, r, 0.0),
    ]
}
