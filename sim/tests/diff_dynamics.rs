//! The differential drive's dynamics (lecture, NOTES.md): coefficients, exponential
//! wheel rates, steady states and a turning pose against a fine reference.
//!
//! Independent tests of the pure simulation core's drive models against the lecture's
//! equations (lecture 2, "Lokomocija mobilnih robota"; see `NOTES.md`). Every expected
//! value is computed from the lecture's formulas in the test itself (closed forms, or a
//! reference integration written here); the implementation is only ever the thing under
//! test. Shared parameters and helpers: `common/mod.rs`.

#![allow(clippy::unwrap_used)]

mod common;

use common::*;

/// A, B computed from the parameters (lecture, NOTES.md): A = m r²/4 + r² I₁/D² + I₀,
/// B = m r²/4 − r² I₁/D², I₁ = I_A + m d² = I_C + 2 m d².
fn lecture_a_b(p: &DiffDynamicsParams) -> (f64, f64) {
    let (m, r, dd) = (p.mass, p.wheel_radius, p.wheel_separation);
    let i1 = p.inertia + 2.0 * m * p.com_offset * p.com_offset;
    (
        m * r * r / 4.0 + r * r * i1 / (dd * dd) + p.wheel_inertia,
        m * r * r / 4.0 - r * r * i1 / (dd * dd),
    )
}

/// Closed form of one decoupled mode M·ẋ = u − K·x: x(t) and ∫₀ᵗ x.
fn mode(x0: f64, x_inf: f64, tau: f64, t: f64) -> (f64, f64) {
    let e = (-t / tau).exp();
    (
        x_inf + (x0 - x_inf) * e,
        x_inf * t + (x0 - x_inf) * tau * (1.0 - e),
    )
}

#[test]
fn dynamics_coefficients_from_the_lecture() {
    let p = dyn_p();
    let (a, b) = lecture_a_b(&p);
    let dm = DiffDynamics(p);
    let (ia, ib) = dm.a_b();
    assert_close(ia, a, 1e-15, "A");
    assert_close(ib, b, 1e-15, "B");
    let (ts, td) = dm.time_constants();
    assert_close(ts, (a + b) / p.friction, 1e-14, "(A+B)/K");
    assert_close(td, (a - b) / p.friction, 1e-14, "(A−B)/K");
    // A + B = m r²/2 + I₀ does not depend on the yaw inertia.
    assert_close(
        a + b,
        p.mass * p.wheel_radius.powi(2) / 2.0 + p.wheel_inertia,
        1e-15,
        "A+B",
    );
    let tq = fleetsim_sim::drive::diff_dynamics::Torques {
        left: 0.3,
        right: -0.7,
    };
    assert_eq!(dm.steady_rates(&tq), [0.3 / p.friction, -0.7 / p.friction]);
}

#[test]
fn dynamics_wheel_rates_follow_the_exponential() {
    let p = dyn_p();
    let (a, b) = lecture_a_b(&p);
    let k = p.friction;
    let (tau_s, tau_d) = ((a + b) / k, (a - b) / k);
    // Two phases of constant torques; the second starts from the first's rates.
    let phases = [((0.3, 0.9), 1.3), ((-0.5, 0.2), 2.1)];
    let mut m = model(DriveSpec::DiffDynamics(p));
    let mut pose = origin();
    let (mut s0, mut d0) = (0.0, 0.0);
    for ((tl, tr), dur) in phases {
        m.command(&Command::Torques {
            left: tl,
            right: tr,
        })
        .unwrap();
        let (s_inf, d_inf) = ((tr + tl) / k, (tr - tl) / k);
        let n = (dur / DT).round() as usize;
        for j in 1..=n {
            m.step(&mut pose, DT);
            let t = j as f64 * DT;
            let [l, r] = dyn_rates(&m);
            let (s, _) = mode(s0, s_inf, tau_s, t);
            let (dl, _) = mode(d0, d_inf, tau_d, t);
            assert_close(r + l, s, 1e-12, &format!("s at t={t}"));
            assert_close(r - l, dl, 1e-12, &format!("δ at t={t}"));
        }
        let [l, r] = dyn_rates(&m);
        (s0, d0) = (r + l, r - l);
    }
}

#[test]
fn dynamics_one_time_constant_leaves_a_gap_of_one_over_e() {
    let p = dyn_p();
    let (a, b) = lecture_a_b(&p);
    let k = p.friction;
    let (tl, tr) = (0.4, 1.1);
    let (s_inf, d_inf) = ((tr + tl) / k, (tr - tl) / k);
    for (tau, which) in [((a + b) / k, "s"), ((a - b) / k, "δ")] {
        for substeps in [1usize, 10, 100] {
            let mut m = model(DriveSpec::DiffDynamics(p));
            m.command(&Command::Torques {
                left: tl,
                right: tr,
            })
            .unwrap();
            let mut pose = origin();
            for _ in 0..substeps {
                m.step(&mut pose, tau / substeps as f64);
            }
            let [l, r] = dyn_rates(&m);
            let (x, x_inf) = if which == "s" {
                (r + l, s_inf)
            } else {
                (r - l, d_inf)
            };
            let gap = (x_inf - x) / x_inf; // from rest: the gap starts at 1
            let e1 = (-1.0f64).exp();
            assert!(
                ((gap - e1) / e1).abs() <= 1e-12,
                "{which}: gap after one time constant in {substeps} steps is {gap}, want e^-1 = {e1}"
            );
        }
    }
}

#[test]
fn dynamics_steady_rates_are_torque_over_friction() {
    let p = dyn_p();
    let (a, b) = lecture_a_b(&p);
    let k = p.friction;
    let tau_max = ((a + b) / k).max((a - b) / k);
    for (tl, tr) in [(0.4, 1.1), (-2.0, 2.0), (0.0, -0.3)] {
        let mut m = model(DriveSpec::DiffDynamics(p));
        m.command(&Command::Torques {
            left: tl,
            right: tr,
        })
        .unwrap();
        let mut pose = origin();
        let n = (50.0 * tau_max / DT).ceil() as usize;
        for _ in 0..n {
            m.step(&mut pose, DT);
        }
        let [l, r] = dyn_rates(&m);
        assert!(
            (l - tl / k).abs() <= 1e-12 * (tl / k).abs().max(1.0),
            "θ̇_L = {l}, want {}",
            tl / k
        );
        assert!(
            (r - tr / k).abs() <= 1e-12 * (tr / k).abs().max(1.0),
            "θ̇_R = {r}, want {}",
            tr / k
        );
        // The published twist is the kinematics of those rates: v = r(θ̇R+θ̇L)/2, ω = r(θ̇R−θ̇L)/D.
        let rad = p.wheel_radius;
        assert_twist(
            m.twist(),
            Twist::new(
                rad * (tr + tl) / k / 2.0,
                0.0,
                rad * (tr - tl) / k / p.wheel_separation,
            ),
            1e-12,
            "steady twist",
        );
    }
}

#[test]
fn dynamics_equal_torques_drive_a_straight_line() {
    let p = dyn_p();
    let (a, b) = lecture_a_b(&p);
    let k = p.friction;
    let tau_s = (a + b) / k;
    let r = p.wheel_radius;
    let mut m = model(DriveSpec::DiffDynamics(p));
    let mut pose = origin();
    let (mut x0, mut s0, mut t0) = (0.0, 0.0, 0.0);
    for (tq, dur) in [(0.5, 2.0), (-0.2, 3.0), (0.0, 1.5)] {
        m.command(&Command::Torques {
            left: tq,
            right: tq,
        })
        .unwrap();
        let s_inf = 2.0 * tq / k;
        let n = (dur / DT).round() as usize;
        for j in 1..=n {
            m.step(&mut pose, DT);
            let t = j as f64 * DT;
            // x = ∫ v dt = (r/2)·∫ s dt
            let (_, s_int) = mode(s0, s_inf, tau_s, t);
            let x = x0 + r / 2.0 * s_int;
            assert!(
                pose.translation.y == 0.0 && pose.rotation.angle() == 0.0,
                "left the line: {pose}"
            );
            assert_close(pose.translation.x, x, 1e-9, &format!("x at t={}", t0 + t));
        }
        let [l, rr] = dyn_rates(&m);
        assert_eq!(l, rr);
        (x0, s0, t0) = (pose.translation.x, l + rr, t0 + dur);
    }
}

#[test]
fn dynamics_turning_pose_matches_a_fine_reference() {
    let p = dyn_p();
    let (a, b) = lecture_a_b(&p);
    let k = p.friction;
    let (tau_s, tau_d) = ((a + b) / k, (a - b) / k);
    let (rad, sep) = (p.wheel_radius, p.wheel_separation);
    let (tl, tr) = (0.2, 0.6);
    let (s_inf, d_inf) = ((tr + tl) / k, (tr - tl) / k);
    let mut m = model(DriveSpec::DiffDynamics(p));
    m.command(&Command::Torques {
        left: tl,
        right: tr,
    })
    .unwrap();
    let mut pose = origin();
    let total = 200;
    for _ in 0..total {
        m.step(&mut pose, DT);
    }
    // Reference: unicycle with v = r s(t)/2, ω = r δ(t)/D, RK4 on 200 000 substeps.
    let f = |t: f64, th: f64| {
        let v = rad * mode(0.0, s_inf, tau_s, t).0 / 2.0;
        let w = rad * mode(0.0, d_inf, tau_d, t).0 / sep;
        [v * th.cos(), v * th.sin(), w]
    };
    let t_end = total as f64 * DT;
    let n = 200_000;
    let h = t_end / n as f64;
    let mut s = [0.0f64; 3];
    for i in 0..n {
        let t = i as f64 * h;
        let k1 = f(t, s[2]);
        let k2 = f(t + h / 2.0, s[2] + h / 2.0 * k1[2]);
        let k3 = f(t + h / 2.0, s[2] + h / 2.0 * k2[2]);
        let k4 = f(t + h, s[2] + h * k3[2]);
        for (j, sj) in s.iter_mut().enumerate() {
            *sj += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
        }
    }
    // θ has a closed form: θ = (r/D)·∫δ dt.
    let th = rad / sep * mode(0.0, d_inf, tau_d, t_end).1;
    assert_close(s[2], th, 1e-12, "reference θ");
    assert_pose(&pose, (s[0], s[1], th), 1e-9, "diff_dynamics turning pose");
}
