//! The differential drive against the lecture's closed form (**), through the model
//! and through a world's step.
//!
//! Independent tests of the pure simulation core's drive models against the lecture's
//! equations (lecture 2, "Lokomocija mobilnih robota"; see `NOTES.md`). Every expected
//! value is computed from the lecture's formulas in the test itself (closed forms, or a
//! reference integration written here); the implementation is only ever the thing under
//! test. Shared parameters and helpers: `common/mod.rs`.

#![allow(clippy::unwrap_used)]

mod common;

use common::*;

/// The lecture's eq. (**): pose at t from the origin for constant v_L ≠ v_R.
fn star_star(d: f64, vl: f64, vr: f64, t: f64) -> (f64, f64, f64) {
    let k = d / 2.0 * (vr + vl) / (vr - vl);
    let th = t * (vr - vl) / d;
    (k * th.sin(), -k * th.cos() + k, th)
}

#[test]
fn differential_matches_closed_form_star_star() {
    let p = diff_p();
    let d = p.wheel_separation;
    let cases = [
        (0.3, 0.5),
        (0.5, 0.3),
        (-0.2, 0.6),
        (0.9, -0.1),
        (-0.4, -0.7),
        (-1.0, 0.999),
        (0.1, 0.1 + 1e-7),
        (1.0, 0.97),
    ];
    for (vl, vr) in cases {
        let mut m = model(DriveSpec::Differential(p));
        assert!(!m
            .command(&Command::Wheels {
                left: vl,
                right: vr
            })
            .unwrap());
        let mut pose = origin();
        for k in 1..=N {
            m.step(&mut pose, DT);
            if k % 500 == 0 {
                let t = k as f64 * DT;
                assert_pose(
                    &pose,
                    star_star(d, vl, vr, t),
                    1e-9,
                    &format!("(**) vL={vl} vR={vr} t={t}"),
                );
            }
        }
        // Wheel rotations: φ = v·t/r.
        let t = N as f64 * DT;
        match m.report() {
            DriveState::Differential(DifferentialState {
                wheel_speeds,
                wheel_angles,
            }) => {
                assert_eq!(wheel_speeds, [vl, vr]);
                let (al, ar) = (vl * t / p.wheel_radius, vr * t / p.wheel_radius);
                assert_close(
                    wheel_angles[0],
                    al,
                    1e-11 * al.abs().max(1.0),
                    "left wheel angle",
                );
                assert_close(
                    wheel_angles[1],
                    ar,
                    1e-11 * ar.abs().max(1.0),
                    "right wheel angle",
                );
            }
            other => panic!("{other:?}"),
        }
    }
}

#[test]
fn differential_closed_form_through_world_step() {
    let p = diff_p();
    let mut w = World::new();
    w.spawn(
        vec![robot("d", DriveSpec::Differential(p), Pose::default())],
        0.0,
        0.0,
    )
    .unwrap();
    let (vl, vr) = (0.25, 0.65);
    w.command(
        "d",
        &Command::Wheels {
            left: vl,
            right: vr,
        },
        0.0,
    )
    .unwrap();
    for _ in 0..N {
        w.step(DT);
    }
    assert_eq!(w.steps(), N as u64);
    let t = N as f64 * DT;
    assert_close(w.time(), t, 1e-9, "world time");
    let h = w.handle("d").unwrap();
    let pose = *w.pose(h).unwrap();
    assert_pose(
        &pose,
        star_star(p.wheel_separation, vl, vr, t),
        1e-9,
        "world (**)",
    );
    // The published state agrees with the pose.
    let st = w.state("d").unwrap();
    let (x, y, th) = star_star(p.wheel_separation, vl, vr, t);
    assert_close(st.pose.x, x, 1e-9, "state x");
    assert_close(st.pose.y, y, 1e-9, "state y");
    assert!(ang_err(st.pose.theta, th) <= 1e-9);
    assert!(st.pose.theta > -PI && st.pose.theta <= PI);
    assert_twist(
        st.twist,
        Twist::new((vr + vl) / 2.0, 0.0, (vr - vl) / p.wheel_separation),
        1e-15,
        "state twist",
    );
}

#[test]
fn differential_straight_line() {
    let p = diff_p();
    for v in [0.5, 0.7, -0.6, 1.0] {
        let mut m = model(DriveSpec::Differential(p));
        m.command(&Command::Wheels { left: v, right: v }).unwrap();
        let mut pose = origin();
        for k in 1..=N {
            m.step(&mut pose, DT);
            let t = k as f64 * DT;
            assert!(
                pose.translation.y.abs() <= 1e-12,
                "y = {}",
                pose.translation.y
            );
            assert!(pose.rotation.angle().abs() <= 1e-12);
            // 10 000 additions of v·dt (not a binary fraction) round: compare relatively.
            assert!(
                (pose.translation.x - v * t).abs() <= 1e-12 * (v * t).abs().max(1.0),
                "x = {} vs {}",
                pose.translation.x,
                v * t
            );
        }
    }
    // With a binary step every addition is exact, so x = v·t to 1e-12 absolutely.
    let dt = 1.0 / 128.0;
    let mut m = model(DriveSpec::Differential(p));
    m.command(&Command::Wheels {
        left: 0.5,
        right: 0.5,
    })
    .unwrap();
    let mut pose = origin();
    for _ in 0..12_800 {
        m.step(&mut pose, dt);
    }
    assert!((pose.translation.x - 0.5 * 100.0).abs() <= 1e-12);
    assert!(pose.translation.y.abs() <= 1e-12);
}

#[test]
fn differential_spins_in_place() {
    let p = diff_p();
    let d = p.wheel_separation;
    for v in [0.3, -0.8, 1.0] {
        let mut m = model(DriveSpec::Differential(p));
        m.command(&Command::Wheels { left: -v, right: v }).unwrap();
        let start = iso(1.5, -2.0, 0.4);
        let mut pose = start;
        for k in 1..=N {
            m.step(&mut pose, DT);
            let t = k as f64 * DT;
            assert!(pos_err(&pose, 1.5, -2.0) <= 1e-12, "drifted to {pose}");
            if k % 100 == 0 {
                assert!(ang_err(pose.rotation.angle(), 0.4 + 2.0 * v * t / d) <= 1e-9);
            }
        }
    }
}

#[test]
fn differential_helpers_follow_the_lecture() {
    let dd = Differential(diff_p());
    let d = dd.wheel_separation;
    let w = dd.wheel_speeds(0.3, 1.2);
    assert_close(w.right, 0.3 + 1.2 * d / 2.0, 1e-15, "v_R");
    assert_close(w.left, 0.3 - 1.2 * d / 2.0, 1e-15, "v_L");
    let tw = dd.body_twist(&w);
    assert_twist(tw, Twist::new(0.3, 0.0, 1.2), 1e-15, "body twist");
    // R = (D/2)(vR+vL)/(vR−vL) = v/ω
    assert_close(dd.turning_radius(&w), 0.3 / 1.2, 1e-15, "R");
    let spin = dd.wheel_speeds(0.0, 1.0);
    assert_eq!(dd.turning_radius(&spin), 0.0);
    assert!(dd.turning_radius(&dd.wheel_speeds(0.4, 0.0)).is_infinite());
}
