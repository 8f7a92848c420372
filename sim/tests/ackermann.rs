//! The Ackermann car: wheel angles that satisfy the Ackermann condition, the ICC circle,
//! the steering rate limit, and a moving steer against a fine reference integration.
//!
//! Independent tests of the pure simulation core's drive models against the lecture's
//! equations (lecture 2, "Lokomocija mobilnih robota"; see `NOTES.md`). Every expected
//! value is computed from the lecture's formulas in the test itself (closed forms, or a
//! reference integration written here); the implementation is only ever the thing under
//! test. Shared parameters and helpers: `common/mod.rs`.

#![allow(clippy::unwrap_used)]

mod common;

use common::*;

/// Lecture 2.2.4 (corrected, NOTES.md): cot α_outer − cot α_inner = D/d,
/// cot α = cot α_inner + D/(2d), the inner wheel turning more.
#[test]
fn ackermann_wheel_angles_satisfy_the_ackermann_condition() {
    for p in [
        ack_p(),
        AckermannParams {
            wheelbase: 0.4,
            track: 0.6,
            ..ack_p()
        },
        AckermannParams {
            wheelbase: 2.7,
            track: 1.6,
            ..ack_p()
        },
    ] {
        let a = Ackermann(p);
        let (d, tr) = (p.wheelbase, p.track);
        assert_eq!(a.wheel_steer(0.0), [0.0, 0.0]);
        for alpha in [0.01, 0.05, 0.2, 0.45, 0.6, -0.01, -0.05, -0.2, -0.45, -0.6] {
            let [l, r] = a.wheel_steer(alpha);
            // α > 0 turns left: the left wheel is inner.
            let (inner, outer) = if alpha > 0.0 { (l, r) } else { (r, l) };
            assert_eq!(inner.signum(), alpha.signum());
            assert_eq!(outer.signum(), alpha.signum());
            assert!(
                inner.abs() > alpha.abs() && alpha.abs() > outer.abs(),
                "α={alpha}: inner {inner} outer {outer}"
            );
            let cot = |x: f64| x.abs().cos() / x.abs().sin();
            let tol = 1e-12 * cot(alpha).max(1.0);
            assert_close(
                cot(outer) - cot(inner),
                tr / d,
                tol,
                &format!("cot α_o − cot α_i, α={alpha}"),
            );
            assert_close(
                cot(alpha),
                cot(inner) + tr / (2.0 * d),
                tol,
                &format!("cot α, α={alpha}"),
            );
            // Geometry: each wheel's axle passes through the ICC (0, R), wheels at (d, ±D/2).
            let big_r = d * alpha.cos() / alpha.sin();
            for (angle, yw) in [(l, tr / 2.0), (r, -tr / 2.0)] {
                let dot = d * angle.cos() + (yw - big_r) * angle.sin();
                assert!(
                    dot.abs() <= 1e-12 * big_r.abs().max(1.0),
                    "wheel axle misses the ICC: {dot}"
                );
            }
            assert_close(
                a.turning_radius(alpha),
                big_r,
                1e-12 * big_r.abs(),
                "R = d cot α",
            );
        }
        assert_close(
            a.min_turning_radius(),
            d / p.max_steer_angle.tan(),
            1e-12,
            "min turning radius",
        );
    }
}

#[test]
fn ackermann_constant_steer_is_the_icc_circle() {
    let p = ack_p();
    let d = p.wheelbase;
    let p0: (f64, f64, f64) = (-0.5, 2.0, 2.5);
    for alpha in [0.2, -0.2, 0.6, -0.45] {
        for v in [1.2, -0.7] {
            let mut m = model(DriveSpec::Ackermann(p));
            // Steer at standstill first: the pose must not move while α settles.
            m.command(&Command::Ackermann {
                v: 0.0,
                steer: alpha,
            })
            .unwrap();
            let mut pose = iso(p0.0, p0.1, p0.2);
            let settle = (alpha.abs() / p.max_steer_rate / DT).ceil() as usize + 1;
            for _ in 0..settle {
                m.step(&mut pose, DT);
            }
            assert_pose(&pose, p0, 1e-15, "moved at v = 0");
            let (steer, target, wheels) = ack_state(&m);
            assert_eq!(steer, alpha);
            assert_eq!(target, alpha);
            // The published wheel angles satisfy the Ackermann condition too.
            let cot = |x: f64| x.abs().cos() / x.abs().sin();
            let (inner, outer) = if alpha > 0.0 {
                (wheels[0], wheels[1])
            } else {
                (wheels[1], wheels[0])
            };
            assert_close(
                cot(outer) - cot(inner),
                p.track / d,
                1e-12,
                "published wheel_steer",
            );

            m.command(&Command::Ackermann { v, steer: alpha }).unwrap();
            // Lecture 2.2.4: ẋ = v cos α cos θ, ẏ = v cos α sin θ, θ̇ = (v/d) sin α.
            let (vb, omega) = (v * alpha.cos(), v * alpha.sin() / d);
            let r = d * alpha.cos() / alpha.sin();
            let (cx, cy) = (p0.0 - r * p0.2.sin(), p0.1 + r * p0.2.cos());
            for k in 1..=1500 {
                m.step(&mut pose, DT);
                let rho = (pose.translation.x - cx).hypot(pose.translation.y - cy);
                assert_close(rho, r.abs(), 1e-9, "distance to the ICC");
                if k % 100 == 0 {
                    let t = k as f64 * DT;
                    assert_pose(
                        &pose,
                        icc_rotation(p0, vb, omega, t),
                        1e-9,
                        &format!("ackermann α={alpha} v={v} t={t}"),
                    );
                }
            }
        }
    }
}

#[test]
fn ackermann_tracks_the_set_point_at_the_rate_limit() {
    for (target, rate) in [(0.437, 1.0), (-0.37, 0.8), (0.6, 0.25), (-0.6, 3.0)] {
        let p = AckermannParams {
            max_steer_rate: rate,
            ..ack_p()
        };
        let mut m = model(DriveSpec::Ackermann(p));
        m.command(&Command::Ackermann {
            v: 0.7,
            steer: target,
        })
        .unwrap();
        let mut pose = origin();
        for k in 1..=300 {
            m.step(&mut pose, DT);
            let (a, tgt, _) = ack_state(&m);
            assert_eq!(tgt, target);
            let expected = target.signum() * (k as f64 * DT * rate).min(target.abs());
            assert_close(
                a,
                expected,
                1e-12,
                &format!("α after {k} steps (target {target}, rate {rate})"),
            );
            assert!(a.abs() <= p.max_steer_angle);
        }
        assert_eq!(ack_state(&m).0, target, "set-point reached exactly");
        // And back towards a new set-point, at the same rate.
        let back = -0.1 * target.signum();
        m.command(&Command::Ackermann {
            v: 0.7,
            steer: back,
        })
        .unwrap();
        for k in 1..=300 {
            m.step(&mut pose, DT);
            let a = ack_state(&m).0;
            let expected = if target > back {
                (target - k as f64 * DT * rate).max(back)
            } else {
                (target + k as f64 * DT * rate).min(back)
            };
            assert_close(a, expected, 1e-12, "α on the way back");
        }
        // Stop holds the steering angle.
        m.command(&Command::Stop {}).unwrap();
        m.step(&mut pose, DT);
        let (a, tgt, _) = ack_state(&m);
        assert_eq!((a, tgt), (back, back));
        assert_eq!(m.twist(), Twist::new(0.0, 0.0, 0.0));
    }
}

#[test]
fn ackermann_rate_command_stops_at_the_limit() {
    let p = ack_p();
    for u in [0.7, -0.7, 1.0, -0.05] {
        let mut m = model(DriveSpec::Ackermann(p));
        m.command(&Command::AckermannRate {
            v: 0.5,
            steer_rate: u,
        })
        .unwrap();
        let mut pose = origin();
        let mut reached = false;
        for k in 1..=2000 {
            m.step(&mut pose, DT);
            let (a, tgt, _) = ack_state(&m);
            assert_eq!(tgt, u.signum() * p.max_steer_angle);
            assert!(
                a.abs() <= p.max_steer_angle,
                "α = {a} beyond ±{}",
                p.max_steer_angle
            );
            let expected = u.signum() * (k as f64 * DT * u.abs()).min(p.max_steer_angle);
            assert_close(a, expected, 1e-12, &format!("α after {k} steps at α̇ = {u}"));
            reached |= a == u.signum() * p.max_steer_angle;
        }
        assert!(reached, "α̇ = {u} never reached the limit exactly");
    }
    // α̇ = 0 holds the angle.
    let mut m = model(DriveSpec::Ackermann(p));
    m.command(&Command::Ackermann { v: 0.0, steer: 0.3 })
        .unwrap();
    let mut pose = origin();
    for _ in 0..100 {
        m.step(&mut pose, DT);
    }
    m.command(&Command::AckermannRate {
        v: 0.5,
        steer_rate: 0.0,
    })
    .unwrap();
    for _ in 0..100 {
        m.step(&mut pose, DT);
        assert_eq!(ack_state(&m).0, 0.3);
    }
}

#[test]
fn ackermann_twist_beyond_the_steering_limit_never_exceeds_it() {
    let p = ack_p();
    let mut m = model(DriveSpec::Ackermann(p));
    // R = v/ω = 0.1 < d·cot α_max.
    assert!(m
        .command(&Command::twist(Twist::new(0.5, 0.0, 5.0)))
        .unwrap());
    let mut pose = origin();
    for _ in 0..200 {
        m.step(&mut pose, DT);
        assert!(ack_state(&m).0.abs() <= p.max_steer_angle);
    }
    assert_eq!(ack_state(&m).0, p.max_steer_angle);
    // Keeps v_x, turns as tightly as the limit allows: ω = v_x tan α_max / d.
    assert_twist(
        m.twist(),
        Twist::new(0.5, 0.0, 0.5 * p.max_steer_angle.tan() / p.wheelbase),
        1e-12,
        "clamped ackermann twist",
    );
}

/// Reference for a steered car: ẋ = v cos α cos θ, ẏ = v cos α sin θ, θ̇ = (v/d) sin α with
/// α(τ) = α0 + rate·min(τ, t_move): classical RK4 with `n` substeps over the moving phase,
/// then the exact arc.
#[allow(clippy::too_many_arguments)]
fn car_reference(
    p0: (f64, f64, f64),
    v: f64,
    d: f64,
    a0: f64,
    rate: f64,
    t_move: f64,
    t: f64,
    n: usize,
) -> (f64, f64, f64) {
    let f = |tau: f64, th: f64| {
        let a = a0 + rate * tau;
        [
            v * a.cos() * th.cos(),
            v * a.cos() * th.sin(),
            v * a.sin() / d,
        ]
    };
    let t1 = t.min(t_move);
    let h = t1 / n as f64;
    let mut s = [p0.0, p0.1, p0.2];
    for i in 0..n {
        let tau = i as f64 * h;
        let k1 = f(tau, s[2]);
        let k2 = f(tau + h / 2.0, s[2] + h / 2.0 * k1[2]);
        let k3 = f(tau + h / 2.0, s[2] + h / 2.0 * k2[2]);
        let k4 = f(tau + h, s[2] + h * k3[2]);
        for (j, sj) in s.iter_mut().enumerate() {
            *sj += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
        }
    }
    let rest = t - t1;
    if rest <= 0.0 {
        return (s[0], s[1], s[2]);
    }
    let a = a0 + rate * t_move;
    let (vb, omega) = (v * a.cos(), v * a.sin() / d);
    if omega == 0.0 {
        return body_twist_closed_form((s[0], s[1], s[2]), Twist::new(vb, 0.0, 0.0), rest);
    }
    icc_rotation((s[0], s[1], s[2]), vb, omega, rest)
}

#[test]
fn ackermann_moving_steer_matches_a_fine_reference() {
    let p = ack_p();
    let d = p.wheelbase;
    let p0 = (0.2, -0.3, 0.9);
    // (v, set-point or rate command, α0 → target, rate)
    struct Case {
        v: f64,
        cmd: Command,
        target: f64,
        rate: f64,
    }
    let cases = [
        Case {
            v: 1.0,
            cmd: Command::Ackermann {
                v: 1.0,
                steer: 0.437,
            },
            target: 0.437,
            rate: 1.0,
        },
        Case {
            v: -0.8,
            cmd: Command::Ackermann {
                v: -0.8,
                steer: -0.55,
            },
            target: -0.55,
            rate: -1.0,
        },
        Case {
            v: 1.4,
            cmd: Command::AckermannRate {
                v: 1.4,
                steer_rate: 0.35,
            },
            target: 0.6,
            rate: 0.35,
        },
        Case {
            v: 0.9,
            cmd: Command::AckermannRate {
                v: 0.9,
                steer_rate: -0.9,
            },
            target: -0.6,
            rate: -0.9,
        },
    ];
    for c in cases {
        let mut m = model(DriveSpec::Ackermann(p));
        m.command(&c.cmd).unwrap();
        let t_move = c.target / c.rate;
        let mut pose = iso(p0.0, p0.1, p0.2);
        let total = ((t_move + 1.0) / DT) as usize;
        let mut checked_mid = false;
        for k in 1..=total {
            m.step(&mut pose, DT);
            let t = k as f64 * DT;
            // While α moves (RK4 in the model), just after it settles (the partial step),
            // and on the final arc.
            let near_settle = (t - t_move).abs() < 2.0 * DT;
            if k % 7 == 0 || near_settle || k == total {
                checked_mid |= t < t_move;
                let want = car_reference(p0, c.v, d, 0.0, c.rate, t_move, t, 10_000);
                assert_pose(
                    &pose,
                    want,
                    1e-9,
                    &format!("moving steer v={} rate={} t={t}", c.v, c.rate),
                );
            }
        }
        assert!(checked_mid);
    }
}
