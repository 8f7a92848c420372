//! Exact planar (SE(2)) motion for a constant body twist, the small-angle series it rests on, and a quadrature rule.

use fleetsim_proto::Twist;
use nalgebra::{Isometry2, Translation2, UnitComplex};

/// Below this |φ| = |ω·Δt| the ratios sin φ/φ and (1 − cos φ)/φ use their series.
const SERIES_BELOW: f64 = 1e-4;

/// Below this |x|, [`sin_cos`] and [`sin_cos_ratios`] sum the Taylor series (to x¹¹ and
/// x¹², whose remainders are under 3e-18 here) instead of calling the library.
const SMALL_ANGLE: f64 = 0.25;

/// Taylor coefficients of sin x/x = Σ (−1)ᵏ x²ᵏ/(2k+1)! to x¹⁰ (the next term, x¹²/13!,
/// is under 1e-17 at |x| = 0.25): the first six of [`SIN_R`].
const SINC: [f64; 6] = part(&SIN_R, 0, 1.0);

/// Taylor coefficients of (1 − cos x)/x² = Σ (−1)ᵏ x²ᵏ/(2k+2)! to x¹⁰ (the next term of
/// (1 − cos x)/x, x¹³/14!, is under 1e-18 at |x| = 0.25): [`COS_R`] after its first,
/// negated.
const COSC: [f64; 6] = part(&COS_R, 1, -1.0);

/// `N` coefficients of `c` from index `from`, each times `sign`.
const fn part<const N: usize>(c: &[f64; 9], from: usize, sign: f64) -> [f64; N] {
    let mut out = [0.0; N];
    let mut k = 0;
    while k < N {
        out[k] = sign * c[from + k];
        k += 1;
    }
    out
}

/// Below this |x| the series stop at x⁶: the next terms, x⁸/9! and x⁹/10!, are under
/// 2e-18 here. The turn of one step of a robot is almost always this small.
const TINY_ANGLE: f64 = 1.0 / 32.0;

/// sin x/x and (1 − cos x)/x for |x| < [`SMALL_ANGLE`], by their Taylor series in
/// Estrin's form (x², x⁴, x⁸ and independent pairs: a dependency chain of four products
/// instead of Horner's eleven), to x⁶ below [`TINY_ANGLE`] and to x¹⁰ above it;
/// multiplies only: within an ulp or two of the library's values.
#[inline(always)]
fn series(x: f64) -> (f64, f64) {
    if x.abs() < TINY_ANGLE {
        return series_short(x);
    }
    let (short, tail) = series_parts(x);
    (short.0 + tail.0, x * (short.1 + tail.1))
}

/// The series' sums for sin x/x and (1 − cos x)/x², to x⁶ and from x⁸ to x¹⁰ (added in
/// that order, the long sums are [`series`]'s).
#[inline(always)]
fn series_parts(x: f64) -> ((f64, f64), (f64, f64)) {
    let x2 = x * x;
    let x4 = x2 * x2;
    let x8 = x4 * x4;
    let tail = |c: &[f64; 6]| x8 * (c[4] + c[5] * x2);
    (short_sums(x2, x4), (tail(&SINC), tail(&COSC)))
}

/// The sums to x⁶ of sin x/x and (1 − cos x)/x², from x² and x⁴.
#[inline(always)]
fn short_sums(x2: f64, x4: f64) -> (f64, f64) {
    let short = |c: &[f64; 6]| (c[0] + c[1] * x2) + x4 * (c[2] + c[3] * x2);
    (short(&SINC), short(&COSC))
}

/// (sin x, cos x): for the small angles of one step (|x| < 0.25) by their Taylor series
/// to within 1e-17 (a few multiplies, no range reduction, no division); up to
/// [`REDUCED_BELOW`] by [`sin_cos_reduced`]; past it, the library's `sin_cos`. Every step
/// of a commanded robot turns by such an angle.
#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    if x.abs() >= SMALL_ANGLE {
        return sin_cos_reduced(x);
    }
    let (a, b) = series(x);
    (x * a, 1.0 - x * b)
}

/// [`sin_cos`] of each of `x`, the same bits element by element (see
/// [`sin_cos_ratios_lanes`]).
#[inline]
pub fn sin_cos_lanes<const N: usize>(x: [f64; N]) -> ([f64; N], [f64; N]) {
    let [s, c, _, _] = sin_cos_ratios_lanes(x);
    (s, c)
}

/// [`sin_cos_ratios`] of each of `x`, the same bits element by element: while every |x|
/// is below the series' bound (0.25), as straight-line arithmetic over the lanes, which
/// the compiler vectorises (the series' two lengths selected lane by lane); else element
/// by element.
#[inline(always)]
pub fn sin_cos_ratios_lanes<const N: usize>(x: [f64; N]) -> [[f64; N]; 4] {
    // Every lane at once (`&`, not a short circuit: one compare of the lanes, one
    // branch); NaN fails `<`.
    let below = |bound: f64| x.iter().fold(true, |all, v| all & (v.abs() < bound));
    if !below(SMALL_ANGLE) {
        return ratios_each(x);
    }
    let (mut a, mut b) = ([0.0; N], [0.0; N]);
    if below(TINY_ANGLE) {
        // The turns of a step: the short series only ([`series_short`], lane by lane
        // in the same order of operations, so that the lanes pair up in vectors).
        let x2 = x.map(|v| v * v);
        let x4 = x2.map(|v| v * v);
        for k in 0..N {
            let (sa, sb) = short_sums(x2[k], x4[k]);
            (a[k], b[k]) = (sa, x[k] * sb);
        }
    } else {
        for k in 0..N {
            (a[k], b[k]) = series_select(x[k]);
        }
    }
    let mut out = [[0.0; N]; 4];
    for k in 0..N {
        out[0][k] = x[k] * a[k];
        out[1][k] = 1.0 - x[k] * b[k];
    }
    out[2] = a;
    out[3] = b;
    out
}

/// [`sin_cos_ratios`] element by element.
#[inline(never)]
fn ratios_each<const N: usize>(x: [f64; N]) -> [[f64; N]; 4] {
    let mut out = [[0.0; N]; 4];
    for k in 0..N {
        let [s, c, a, b] = sin_cos_ratios(x[k]);
        (out[0][k], out[1][k], out[2][k], out[3][k]) = (s, c, a, b);
    }
    out
}

/// [`series`] for |x| < [`TINY_ANGLE`] (the same values there).
#[inline(always)]
fn series_short(x: f64) -> (f64, f64) {
    let x2 = x * x;
    let (a, b) = short_sums(x2, x2 * x2);
    (a, x * b)
}

/// [`series`] without a branch: both lengths, selected by |x| (the same values).
#[inline(always)]
fn series_select(x: f64) -> (f64, f64) {
    let (short, tail) = series_parts(x);
    let tiny = x.abs() < TINY_ANGLE;
    let pick = |a: f64, b: f64| if tiny { a } else { b };
    (
        pick(short.0, short.0 + tail.0),
        x * pick(short.1, short.1 + tail.1),
    )
}

/// Past this |x| (rad), [`sin_cos`] calls the library: the three-part reduction below
/// keeps its error under an ulp of 1 to here.
pub const REDUCED_BELOW: f64 = 1.0e5;

/// π/2 in three parts (fdlibm's `pio2_1`, `pio2_2`, `pio2_2t`): the first two have 33
/// significant bits, so that k·part is exact for |k| < 2²⁰.
const PIO2: [f64; 3] = [
    1.570_796_326_734_125_6,
    6.077_100_506_303_966e-11,
    2.022_266_248_795_950_6e-21,
];

/// 1.5·2⁵²: adding and subtracting it rounds an |x| < 2⁵¹ to the nearest integer.
const ROUNDER: f64 = 6_755_399_441_055_744.0;

/// Taylor coefficients of sin r/r to r¹⁶ and of cos r to r¹⁶: on |r| ≤ π/4 the next
/// terms, r¹⁸/19! and r¹⁸/18!, are under 1e-19 and 3e-18.
const SIN_R: [f64; 9] = [
    1.0,
    -1.0 / 6.0,
    1.0 / 120.0,
    -1.0 / 5040.0,
    1.0 / 362_880.0,
    -1.0 / 39_916_800.0,
    1.0 / 6_227_020_800.0,
    -1.0 / 1_307_674_368_000.0,
    1.0 / 355_687_428_096_000.0,
];
const COS_R: [f64; 9] = [
    1.0,
    -1.0 / 2.0,
    1.0 / 24.0,
    -1.0 / 720.0,
    1.0 / 40_320.0,
    -1.0 / 3_628_800.0,
    1.0 / 479_001_600.0,
    -1.0 / 87_178_291_200.0,
    1.0 / 20_922_789_888_000.0,
];

/// (sin x, cos x) for |x| < [`REDUCED_BELOW`] (else the library's): x = k·π/2 + r with
/// |r| ≤ π/4 (Cody–Waite reduction on [`PIO2`], exact to within 1e-30·|k|), the Taylor
/// polynomials of degree 17 and 16 in r in Estrin's form, and the quadrant k mod 4.
/// Only multiplies and adds, no branch but the range check: within 2.5e-16 of the
/// library's values (tested). Out of line: the small-angle paths that call it stay
/// small where they are inlined.
#[inline(never)]
pub fn sin_cos_reduced(x: f64) -> (f64, f64) {
    if x.abs() >= REDUCED_BELOW || x.is_nan() {
        return x.sin_cos();
    }
    let k = (x * std::f64::consts::FRAC_2_PI + ROUNDER) - ROUNDER;
    let r = ((x - k * PIO2[0]) - k * PIO2[1]) - k * PIO2[2];
    let z = r * r;
    let (z2, z4) = (z * z, z * z * (z * z));
    let z8 = z4 * z4;
    let poly = |c: &[f64; 9]| {
        ((c[0] + c[1] * z) + z2 * (c[2] + c[3] * z))
            + z4 * ((c[4] + c[5] * z) + z2 * (c[6] + c[7] * z))
            + z8 * c[8]
    };
    let (s, c) = (r * poly(&SIN_R), poly(&COS_R));
    match (k as i64) & 3 {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

/// (sin x, cos x, sin x/x, (1 − cos x)/x), each continuous through x = 0: by the series
/// of [`sin_cos`] for |x| < 0.25, else from [`sin_cos_reduced`] (and no digits
/// cancel in 1 − cos x: it is formed as sin²x/(1 + cos x) where cos x > 0).
#[inline]
pub fn sin_cos_ratios(x: f64) -> [f64; 4] {
    if x.abs() >= SMALL_ANGLE {
        return ratios_reduced(x);
    }
    let (a, b) = series(x);
    [x * a, 1.0 - x * b, a, b]
}

/// [`sin_cos_ratios`] past the series (out of line: the step's inlined small-angle path
/// stays small).
#[inline(never)]
fn ratios_reduced(x: f64) -> [f64; 4] {
    let (s, c) = sin_cos_reduced(x);
    let (a, b) = ratios(x, s, c);
    [s, c, a, b]
}

/// 3-point Gauss–Legendre nodes on [0, 1] ((1 ∓ √(3/5))/2, 1/2) and their weights: exact
/// for polynomials of degree 5, an error of order h⁷·f⁽⁶⁾ on a step of length h.
pub const GAUSS_LEGENDRE_3: [(f64, f64); 3] = [
    (0.112_701_665_379_258_31, 5.0 / 18.0),
    (0.5, 8.0 / 18.0),
    (0.887_298_334_620_741_7, 5.0 / 18.0),
];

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
/// One [`sin_cos_ratios`] per call: for the small turns of a step, a few multiplies.
#[inline]
pub fn exp(twist: Twist, dt: f64) -> Isometry2<f64> {
    let phi = twist.omega * dt;
    let [s, c, a, b] = sin_cos_ratios(phi);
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

/// [`exp`] of `N` twists, given as lanes of v_x, v_y and ω, over one `dt`: the same bits
/// lane by lane, as lanes of (Δx, Δy, cos φ, sin φ) for [`compose_lanes`]. Straight-line
/// arithmetic over the lanes (the turns through [`sin_cos_ratios_lanes`]), which the
/// compiler evaluates in vector registers, robots side by side.
#[inline(always)]
pub fn exp_lanes<const N: usize>([vx, vy, omega]: [[f64; N]; 3], dt: f64) -> [[f64; N]; 4] {
    let [s, c, a, b] = sin_cos_ratios_lanes(omega.map(|w| w * dt));
    let mut out = [[0.0; N]; 4];
    for k in 0..N {
        out[0][k] = (a[k] * vx[k] - b[k] * vy[k]) * dt;
        out[1][k] = (b[k] * vx[k] + a[k] * vy[k]) * dt;
    }
    out[2] = c;
    out[3] = s;
    out
}

/// One lane of [`exp_lanes`] as a displacement.
#[inline(always)]
pub fn lane<const N: usize>(d: &[[f64; N]; 4], k: usize) -> Isometry2<f64> {
    Isometry2::from_parts(
        Translation2::new(d[0][k], d[1][k]),
        UnitComplex::from_cos_sin_unchecked(d[2][k], d[3][k]),
    )
}

/// [`compose`] of each pose with its displacement, lanes (Δx, Δy, cos φ, sin φ) from
/// [`exp_lanes`]: the same bits pose by pose. Written out as [`compose`]'s operations
/// are (nalgebra's `Isometry2 *= Isometry2`, then `renormalize_fast`, scaling by
/// (3 − |z|²)/2), in their order, over the lanes.
#[inline(always)]
pub fn compose_lanes<const N: usize>(
    poses: &mut [Isometry2<f64>; N],
    [dx, dy, c, s]: &[[f64; N]; 4],
) {
    let mut p = [[0.0; N]; 4];
    for (k, pose) in poses.iter().enumerate() {
        let (t, r) = (&pose.translation.vector, pose.rotation.complex());
        (p[0][k], p[1][k], p[2][k], p[3][k]) = (t.x, t.y, r.re, r.im);
    }
    let [x, y, re, im] = p;
    let mut out = [[0.0; N]; 4];
    for k in 0..N {
        out[0][k] = x[k] + (re[k] * dx[k] - im[k] * dy[k]);
        out[1][k] = y[k] + (im[k] * dx[k] + re[k] * dy[k]);
        let r = re[k] * c[k] - im[k] * s[k];
        let i = re[k] * s[k] + im[k] * c[k];
        let scale = 0.5 * (3.0 - (r * r + i * i));
        out[2][k] = r * scale;
        out[3][k] = i * scale;
    }
    for (k, pose) in poses.iter_mut().enumerate() {
        *pose = lane(&out, k);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn series_match_the_library_through_the_switch() {
        // Across the small-angle range, its edge and past it: sin, cos within an ulp or
        // two of the library's (2.5e-16), the ratios within 3.5e-16 of sin x/x and
        // (1 − cos x)/x from the library's sin and cos.
        for k in -3000..=3000 {
            let x = f64::from(k) * 1e-4;
            let [s, c, a, b] = sin_cos_ratios(x);
            let (ls, lc) = x.sin_cos();
            assert!((s - ls).abs() <= 2.5e-16, "sin {x}: {s} {ls}");
            assert!((c - lc).abs() <= 2.5e-16, "cos {x}: {c} {lc}");
            assert_eq!(
                (s, c),
                sin_cos(x),
                "sin_cos and sin_cos_ratios agree at {x}"
            );
            if x != 0.0 {
                assert!(
                    (a - ls / x).abs() <= 3.5e-16,
                    "sin x/x at {x}: {a} {}",
                    ls / x
                );
                // (1 − cos x)/x without cancellation: sin²x/((1 + cos x)·x).
                let lb = ls * ls / ((1.0 + lc) * x);
                assert!((b - lb).abs() <= 2e-16, "(1 − cos x)/x at {x}: {b} {lb}");
            } else {
                assert_eq!((a, b), (1.0, 0.0));
            }
        }
    }

    #[test]
    fn the_reduced_sin_cos_is_within_an_ulp_or_two_of_the_library() {
        // Densely over a few turns, then sparsely out to the library's range and past it.
        let dense = (-200_000..=200_000).map(|k| f64::from(k) * 7.3e-5);
        let sparse = (-100_000..=100_000).map(|k| f64::from(k) * 1.000_37);
        let edges = [
            0.25,
            -0.25,
            std::f64::consts::FRAC_PI_4,
            std::f64::consts::FRAC_PI_2,
            std::f64::consts::PI,
            REDUCED_BELOW * (1.0 - f64::EPSILON),
            REDUCED_BELOW,
            1e9,
        ];
        for x in dense.chain(sparse).chain(edges) {
            let (s, c) = sin_cos(x);
            let (ls, lc) = x.sin_cos();
            assert!((s - ls).abs() <= 2.5e-16, "sin {x}: {s} {ls}");
            assert!((c - lc).abs() <= 2.5e-16, "cos {x}: {c} {lc}");
        }
        let (s, c) = sin_cos(f64::NAN);
        assert!(s.is_nan() && c.is_nan());
        let (s, c) = sin_cos(f64::INFINITY);
        assert!(s.is_nan() && c.is_nan());
    }

    #[test]
    fn sin_cos_over_lanes_is_sin_cos_of_each() {
        let sets: [[f64; 4]; 5] = [
            [0.0, 1e-3, -0.02, 0.031_25],
            [0.1, -0.2, 0.249, 1e-300],
            [0.3, 0.0, -2.0, 1e6],
            [f64::NAN, 0.1, 0.2, 0.0],
            [-0.031_25, 0.031_249, 0.24, -1e-9],
        ];
        let bits = |v: [f64; 4]| v.map(f64::to_bits);
        for x in sets {
            let (s, c) = sin_cos_lanes(x);
            let lanes = sin_cos_ratios_lanes(x);
            for k in 0..4 {
                let (s1, c1) = sin_cos(x[k]);
                assert_eq!(s[k].to_bits(), s1.to_bits(), "sin {}", x[k]);
                assert_eq!(c[k].to_bits(), c1.to_bits(), "cos {}", x[k]);
                let one = sin_cos_ratios(x[k]).map(f64::to_bits);
                let each = [0, 1, 2, 3].map(|j| bits(lanes[j])[k]);
                assert_eq!(each, one, "ratios {}", x[k]);
            }
        }
    }

    #[test]
    fn exp_and_compose_over_lanes_are_exp_and_compose_of_each() {
        // Twists across the series' ranges (and past them), poses far from the origin
        // and turned, the rotations a few ulps off unit: bit for bit.
        let bits = |p: &Isometry2<f64>| {
            [
                p.translation.x,
                p.translation.y,
                p.rotation.re,
                p.rotation.im,
            ]
            .map(f64::to_bits)
        };
        let mut seed = 0x9e37_79b9_7f4a_7c15_u64;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        for round in 0..2000 {
            let dt = [0.01, 0.002, 0.5, 1e-6][round % 4];
            let scale = [1.0, 40.0, 1e-7, 3.0][round / 4 % 4];
            let tw: [[f64; 4]; 3] = [(); 3].map(|_| [(); 4].map(|_| next() * scale));
            let mut poses: [Isometry2<f64>; 4] = [(); 4].map(|_| {
                let a = next() * 3.2;
                let off = 1.0 + next() * 1e-15;
                Isometry2::from_parts(
                    Translation2::new(next() * 1e4, next() * 1e4),
                    UnitComplex::from_cos_sin_unchecked(a.cos() * off, a.sin() * off),
                )
            });
            let d = exp_lanes(tw, dt);
            let mut each = poses;
            compose_lanes(&mut poses, &d);
            for k in 0..4 {
                let one = exp(Twist::new(tw[0][k], tw[1][k], tw[2][k]), dt);
                assert_eq!(
                    bits(&lane(&d, k)),
                    bits(&one),
                    "exp, round {round} lane {k}"
                );
                compose(&mut each[k], &one);
                assert_eq!(
                    bits(&poses[k]),
                    bits(&each[k]),
                    "compose, round {round} lane {k}"
                );
            }
        }
    }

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
}
