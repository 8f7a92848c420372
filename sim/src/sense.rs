//! Range sensors: a planar lidar's scan, each beam cast against the static obstacles
//! ([`Static::cast`]) and the footprints of other robots ([`Bodies::cast`]), with the
//! spec's noise drawn from a seeded stream.

use crate::collide::{Bodies, Static};
use crate::rng::Rng;
use fleetsim_proto::sensor::LidarSpec;
use nalgebra::{Isometry2, Point2, Vector2};

/// One scan of `spec` mounted on a robot at `world_from_robot`, as LaserScan ranges
/// (REP 117): the distance along each beam to the first obstacle or footprint in
/// `bodies` (world frame; those owned by the given number, the robot's own, are not
/// seen), +∞ where nothing is within `range_max` or the return dropped
/// out, −∞ where the first thing is nearer than `range_min`. Noise (a normal error per
/// return, then dropout) comes from a stream seeded by `seed`: the same seed gives the
/// same scan, bit for bit.
pub fn scan(
    spec: &LidarSpec,
    world_from_robot: &Isometry2<f64>,
    statics: Option<&Static>,
    bodies: Option<(&Bodies, u32)>,
    seed: u64,
) -> Vec<f32> {
    let mount = Isometry2::new(Vector2::new(spec.pose[0], spec.pose[1]), spec.pose[2]);
    let sensor = world_from_robot * mount;
    let origin = Point2::from(sensor.translation.vector);
    let (first, step) = spec.angles();
    let mut rng = Rng(seed);
    (0..spec.beams)
        .map(|k| {
            let a = first + f64::from(k) * step;
            let dir = sensor.rotation * Vector2::new(a.cos(), a.sin());
            let mut range = statics
                .and_then(|st| st.cast(&origin, &dir, spec.range_max))
                .map_or(f64::INFINITY, |(t, _)| t);
            if let Some((b, own)) = bodies {
                let max = range.min(spec.range_max);
                if let Some((t, _)) = b.cast(&origin, &dir, max, own) {
                    range = range.min(t);
                }
            }
            measure(spec, range, &mut rng)
        })
        .collect()
}

/// A true range as the lidar reports it: noise, dropout, then the limits.
fn measure(spec: &LidarSpec, truth: f64, rng: &mut Rng) -> f32 {
    let mut r = truth;
    if let Some(n) = &spec.noise {
        // Both draws every beam, so that one beam's noise never shifts the next's.
        let (e, u) = (rng.normal(), rng.uniform());
        if r.is_finite() {
            r += n.std * e;
        }
        if u <= n.dropout {
            return f32::INFINITY;
        }
    }
    if r > spec.range_max {
        f32::INFINITY
    } else if r < spec.range_min {
        f32::NEG_INFINITY
    } else {
        r as f32
    }
}
