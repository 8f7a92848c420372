//! Exact planar (SE(2)) motion for a constant body twist, and RK4 on substeps.

use fleetsim_proto::Twist;
use nalgebra::{Isometry2, Translation2, UnitComplex};

/// Below this |φ| = |ω·Δt| the ratios sin φ/φ and (1 − cos φ)/φ use their series.
const SERIES_BELOW: f64 = 1e-4;

/// Below this |x|, [`sin_cos`] sums the Taylor series (to x¹¹ and x¹², whose remainders
/// are under 3e-18 here) instead of calling the library.
const SMALL_ANGLE: f64 = 0.25;

/// (sin x, cos x): for the small angles of one step (|x| < 0.25) by their Taylor series
/// to within 1e-17 (a few multiplies, no range reduction), else the library's
/// `sin_cos`. Every step of a commanded robot turns by such an angle.
#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    if x.abs() >= SMALL_ANGLE {
        return x.sin_cos();
    }
    let x2 = x * x;
    let s = x
        * (1.0
            - x2 / 6.0
                * (1.0 - x2 / 20.0 * (1.0 - x2 / 42.0 * (1.0 - x2 / 72.0 * (1.0 - x2 / 110.0)))));
    let c = 1.0
        - x2 / 2.0
            * (1.0
                - x2 / 12.0
                    * (1.0
                        - x2 / 30.0 * (1.0 - x2 / 56.0 * (1.0 - x2 / 90.0 * (1.0 - x2 / 132.0)))));
    (s, c)
}

/// Body-frame displacement `robot_t_from_robot_t+dt` for the body twist `twist` held
/// for `dt` seconds.
///
/// This is the lecture's exact step for the differential drive (2.2.1, the 3×3 rotation of
/// the pose about the ICC by ω·Δt, with ICC = (x − R sin θ, y + R cos θ), R = v/ω),
/// written as the SE(2) exponential so that it also covers a lateral speed v_y (the
/// omnidirectional drives, 2.2.5) and stays continuous as ω → 0 (R → ∞, the lecture's
/// straight-line case (***)). With φ = ω·Δt:
///
/// Δx = (v_x·sin φ/φ − v_y·(1 − cos φ)/φ)·Δt,  Δy = (v_x·(1 − cos φ)/φ + v_y·sin φ/φ)·Δt,
/// Δθ = φ.
///
/// One [`sin_cos`] per call; (1 − cos φ) is formed as sin²φ/(1 + cos φ) where cos φ > 0
/// so that no digits cancel for small φ.
#[inline]
pub fn exp(twist: Twist, dt: f64) -> Isometry2<f64> {
    let phi = twist.omega * dt;
    let (s, c) = sin_cos(phi);
    let (a, b) = ratios(phi, s, c);
    let dx = (a * twist.vx - b * twist.vy) * dt;
    let dy = (b * twist.vx + a * twist.vy) * dt;
    Isometry2::from_parts(
        Translation2::new(dx, dy),
        UnitComplex::from_cos_sin_unchecked(c, s),
    )
}

/// sin φ/φ and (1 − cos φ)/φ, given s = sin φ and c = cos φ.
#[inline]
fn ratios(phi: f64, s: f64, c: f64) -> (f64, f64) {
    if phi.abs() < SERIES_BELOW {
        let p2 = phi * phi;
        // sin φ/φ = 1 − φ²/6 + φ⁴/120 …,  (1 − cos φ)/φ = φ/2 − φ³/24 + φ⁵/720 …
        (
            1.0 - p2 / 6.0 * (1.0 - p2 / 20.0),
            phi * (0.5 - p2 / 24.0 * (1.0 - p2 / 30.0)),
        )
    } else {
        let a = s / phi;
        let b = if c > 0.0 {
            s * a / (1.0 + c)
        } else {
            (1.0 - c) / phi
        };
        (a, b)
    }
}

/// The inverse of [`exp`] for dt = 1: the constant body twist that moves the robot by
/// the body-frame displacement `delta` in unit time (|Δθ| < π). Odometry uses it to find
/// the arc a step of the ground truth followed.
pub fn log(delta: &Isometry2<f64>) -> Twist {
    let (c, s) = (delta.rotation.re, delta.rotation.im);
    let phi = s.atan2(c);
    let (a, b) = ratios(phi, s, c);
    // (Δx, Δy) = [a −b; b a]·(v_x, v_y), and [a −b; b a]⁻¹ = [a b; −b a]/(a² + b²).
    let (dx, dy) = (delta.translation.x, delta.translation.y);
    let k = a * a + b * b;
    Twist::new((a * dx + b * dy) / k, (a * dy - b * dx) / k, phi)
}

/// Apply a body-frame displacement to `world_from_robot`, keeping the rotation unit.
#[inline]
pub fn compose(pose: &mut Isometry2<f64>, delta: &Isometry2<f64>) {
    *pose *= *delta;
    pose.rotation.renormalize_fast();
}

/// Integrate the unicycle ẋ = u(t)·cos θ, ẏ = u(t)·sin θ, θ̇ = ω(t) over `dt` with the
/// classical 4th-order Runge–Kutta method on `substeps` equal substeps, for inputs
/// `f(t) = (u, ω)` that vary within the step (t from 0 to `dt`).
///
/// Returns the body-frame displacement (as [`exp`] does) and the path integral ∫u dt
/// (for wheel angles). The kinematics of every steered or torque-driven model reduce to
/// this form (lecture 2.2.1 (*), 2.2.3, 2.2.4); it is used only where the inputs change
/// inside a step, since [`exp`] is exact for constant ones.
pub fn rk4(dt: f64, substeps: u32, f: impl Fn(f64) -> (f64, f64)) -> (Isometry2<f64>, f64) {
    let n = substeps.max(1);
    let h = dt / f64::from(n);
    // State (x, y, θ, s) relative to the step's start frame.
    let deriv = |t: f64, th: f64| {
        let (u, w) = f(t);
        let (s, c) = th.sin_cos();
        [u * c, u * s, w, u]
    };
    let mut st = [0.0f64; 4];
    for i in 0..n {
        let t = f64::from(i) * h;
        let k1 = deriv(t, st[2]);
        let k2 = deriv(t + h / 2.0, st[2] + h / 2.0 * k1[2]);
        let k3 = deriv(t + h / 2.0, st[2] + h / 2.0 * k2[2]);
        let k4 = deriv(t + h, st[2] + h * k3[2]);
        for j in 0..4 {
            st[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
        }
    }
    (
        Isometry2::new(nalgebra::Vector2::new(st[0], st[1]), st[2]),
        st[3],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_matches_icc_rotation() {
        // v = 0.5, ω = 0.8, Δt = 0.7 from the origin: the lecture's ICC form.
        let (v, w, dt) = (0.5, 0.8, 0.7);
        let d = exp(Twist::new(v, 0.0, w), dt);
        let r = v / w;
        let (x, y) = (r * (w * dt).sin(), r - r * (w * dt).cos());
        assert!((d.translation.x - x).abs() < 1e-15);
        assert!((d.translation.y - y).abs() < 1e-15);
        assert!((d.rotation.angle() - w * dt).abs() < 1e-15);
    }

    #[test]
    fn exp_is_continuous_at_zero_rate() {
        let straight = exp(Twist::new(1.0, 0.2, 0.0), 0.5);
        assert!((straight.translation.x - 0.5).abs() < 1e-15);
        assert!((straight.translation.y - 0.1).abs() < 1e-15);
        for w in [1e-12, 1e-8, 9.9e-5, 1.01e-4, 1e-3] {
            let a = exp(Twist::new(1.0, 0.0, w), 1.0);
            let b = exp(Twist::new(1.0, 0.0, -w), 1.0);
            // even/odd symmetry of the series and the closed form
            assert!((a.translation.x - b.translation.x).abs() < 1e-15);
            assert!((a.translation.y + b.translation.y).abs() < 1e-15);
            // y = (1 − cos ω)/ω ≈ ω/2, x = sin ω/ω ≈ 1 − ω²/6
            assert!((a.translation.y - w / 2.0).abs() <= w * w * w);
            assert!((a.translation.x - (1.0 - w * w / 6.0)).abs() <= w.powi(4));
        }
    }

    #[test]
    fn log_inverts_exp() {
        for t in [
            Twist::new(0.7, 0.0, 1.3),
            Twist::new(-0.4, 0.25, -2.9),
            Twist::new(1.0, -0.5, 3e-6),
            Twist::new(0.0, 0.0, 0.0),
        ] {
            let l = log(&exp(t, 1.0));
            assert!((l.vx - t.vx).abs() < 1e-14, "{t:?} {l:?}");
            assert!((l.vy - t.vy).abs() < 1e-14, "{t:?} {l:?}");
            assert!((l.omega - t.omega).abs() < 1e-14, "{t:?} {l:?}");
        }
    }

    #[test]
    fn rk4_reproduces_constant_twist() {
        let (d, s) = rk4(0.3, 8, |_| (0.7, 1.3));
        let e = exp(Twist::new(0.7, 0.0, 1.3), 0.3);
        assert!((d.translation.vector - e.translation.vector).norm() < 1e-9);
        assert!((s - 0.21).abs() < 1e-15);
    }
}
