//! The tricycle: a constant steer is the ICC circle; a right-angle steer turns in place.
//!
//! Independent tests of the pure simulation core's drive models against the lecture's
//! equations (lecture 2, "Lokomocija mobilnih robota"; see `NOTES.md`). Every expected
//! value is computed from the lecture's formulas in the test itself (closed forms, or a
//! reference integration written here); the implementation is only ever the thing under
//! test. Shared parameters and helpers: `common/mod.rs`.

#![allow(clippy::unwrap_used)]

mod common;

use common::*;

#[test]
fn tricycle_constant_steer_is_the_icc_circle() {
    let p = tri_p();
    let d = p.wheelbase;
    let p0: (f64, f64, f64) = (1.0, -2.0, 0.7);
    for alpha in [0.3, -0.3, 1.0, -1.2, 1.5, 0.05] {
        for vp in [0.8, -0.5] {
            let mut m = model(DriveSpec::Tricycle(p));
            m.command(&Command::Tricycle {
                v: vp,
                steer: alpha,
            })
            .unwrap();
            // Lecture 2.2.3: v = v_p cos α, ω = (v_p/d) sin α, R = d·tan(π/2 − α) = d·cot α.
            let r = d * alpha.cos() / alpha.sin();
            let v = vp * alpha.cos();
            let omega = vp * alpha.sin() / d;
            assert_close(v / omega, r, 1e-12 * r.abs().max(1.0), "R = v/ω");
            assert_close(
                Tricycle(p).turning_radius(alpha),
                r,
                1e-12 * r.abs().max(1.0),
                "turning_radius",
            );
            let (cx, cy) = (p0.0 - r * p0.2.sin(), p0.1 + r * p0.2.cos());
            let mut pose = iso(p0.0, p0.1, p0.2);
            for k in 1..=2000 {
                m.step(&mut pose, DT);
                let t = k as f64 * DT;
                // Stays on the circle of radius |R| about the ICC …
                let rho = (pose.translation.x - cx).hypot(pose.translation.y - cy);
                assert_close(rho, r.abs(), 1e-9, "distance to the ICC");
                // … and is where the rotation about the ICC puts it.
                if k % 100 == 0 {
                    assert_pose(
                        &pose,
                        icc_rotation(p0, v, omega, t),
                        1e-9,
                        &format!("tricycle α={alpha} v_p={vp} t={t}"),
                    );
                }
            }
        }
    }
}

#[test]
fn tricycle_right_angle_turns_in_place() {
    let p = tri_p();
    for (alpha, vp) in [(FRAC_PI_2, 0.8), (-FRAC_PI_2, 0.8), (FRAC_PI_2, -0.4)] {
        let mut m = model(DriveSpec::Tricycle(p));
        m.command(&Command::Tricycle {
            v: vp,
            steer: alpha,
        })
        .unwrap();
        let tw = m.twist();
        // θ̇ = ±v_p/d
        assert_close(tw.omega, alpha.signum() * vp / p.wheelbase, 1e-15, "θ̇");
        let mut pose = iso(0.3, 0.4, -1.0);
        for k in 1..=2000 {
            m.step(&mut pose, DT);
            assert!(pos_err(&pose, 0.3, 0.4) <= 1e-12);
            if k % 100 == 0 {
                let t = k as f64 * DT;
                let th = -1.0 + alpha.signum() * vp / p.wheelbase * t;
                assert!(ang_err(pose.rotation.angle(), th) <= 1e-9);
            }
        }
    }
}
