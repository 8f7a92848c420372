//! Independent tests of the pure simulation core's drive models against the lecture's
//! equations (lecture 2, "Lokomocija mobilnih robota"; see `NOTES.md`).
//!
//! Every expected value here is computed from the lecture's formulas in the test itself
//! (closed forms, or a reference integration written here); the implementation is only
//! ever the thing under test.

#![allow(clippy::unwrap_used)]

use fleetsim_proto::drive::{AckermannState, DiffDynamicsState, DifferentialState};
use fleetsim_proto::spec::{
    AckermannParams, DiffDynamicsParams, DifferentialParams, MecanumParams, Omni3Params,
    SynchronousParams, TricycleParams,
};
use fleetsim_proto::{Command, DriveSpec, DriveState, ErrorCode, Pose, RobotSpec, Twist};
use fleetsim_sim::drive::{
    Ackermann, DiffDynamics, Differential, Mecanum, Omni3, Synchronous, Tricycle,
};
use fleetsim_sim::{se2, DriveModel, Ik, Model, World};
use nalgebra::Isometry2;
use std::f64::consts::{FRAC_PI_2, PI, TAU};

const DT: f64 = 0.01;
const N: usize = 10_000;

// ---------------------------------------------------------------------------------------
// Parameters and helpers
// ---------------------------------------------------------------------------------------

fn diff_p() -> DifferentialParams {
    DifferentialParams {
        wheel_separation: 0.4,
        wheel_radius: 0.05,
        max_wheel_speed: 1.0,
    }
}

fn dyn_p() -> DiffDynamicsParams {
    DiffDynamicsParams {
        wheel_separation: 0.5,
        wheel_radius: 0.1,
        mass: 10.0,
        com_offset: 0.05,
        inertia: 0.5,
        wheel_inertia: 0.01,
        friction: 0.2,
        max_torque: 2.0,
    }
}

fn sync_p() -> SynchronousParams {
    SynchronousParams {
        wheel_radius: 0.05,
        max_speed: 1.0,
        max_steer_rate: 2.0,
    }
}

fn tri_p() -> TricycleParams {
    TricycleParams {
        wheelbase: 0.6,
        wheel_radius: 0.1,
        max_speed: 1.0,
        max_steer_angle: FRAC_PI_2,
        rear_track: None,
    }
}

fn ack_p() -> AckermannParams {
    AckermannParams {
        wheelbase: 0.5,
        track: 0.3,
        wheel_radius: 0.08,
        max_speed: 1.5,
        max_steer_angle: 0.6,
        max_steer_rate: 1.0,
    }
}

fn omni_p() -> Omni3Params {
    Omni3Params {
        wheel_radius: 0.05,
        base_radius: 0.2,
        max_wheel_speed: 1.0,
    }
}

fn mec_p() -> MecanumParams {
    MecanumParams {
        wheel_radius: 0.05,
        half_length: 0.2,
        half_width: 0.15,
        max_wheel_speed: 2.0,
    }
}

fn all_specs() -> [DriveSpec; 7] {
    [
        DriveSpec::Differential(diff_p()),
        DriveSpec::DiffDynamics(dyn_p()),
        DriveSpec::Synchronous(sync_p()),
        DriveSpec::Tricycle(tri_p()),
        DriveSpec::Ackermann(ack_p()),
        DriveSpec::Omni3(omni_p()),
        DriveSpec::Mecanum(mec_p()),
    ]
}

fn model(spec: DriveSpec) -> Model {
    Model::new(&spec).unwrap()
}

fn origin() -> Isometry2<f64> {
    Isometry2::identity()
}

fn iso(x: f64, y: f64, th: f64) -> Isometry2<f64> {
    Isometry2::new(nalgebra::Vector2::new(x, y), th)
}

/// |a − b| modulo 2π, in [0, π].
fn ang_err(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(TAU);
    d.min(TAU - d)
}

fn pos_err(pose: &Isometry2<f64>, x: f64, y: f64) -> f64 {
    (pose.translation.x - x).hypot(pose.translation.y - y)
}

#[track_caller]
fn assert_pose(pose: &Isometry2<f64>, (x, y, th): (f64, f64, f64), tol: f64, what: &str) {
    let ep = pos_err(pose, x, y);
    let eh = ang_err(pose.rotation.angle(), th);
    assert!(
        ep <= tol && eh <= tol,
        "{what}: pose ({}, {}, {}) vs expected ({x}, {y}, {th}): position error {ep:e}, heading error {eh:e}",
        pose.translation.x,
        pose.translation.y,
        pose.rotation.angle()
    );
}

#[track_caller]
fn assert_close(a: f64, b: f64, tol: f64, what: &str) {
    assert!(
        (a - b).abs() <= tol,
        "{what}: {a} vs {b} (diff {:e})",
        (a - b).abs()
    );
}

#[track_caller]
fn assert_twist(a: Twist, b: Twist, tol: f64, what: &str) {
    assert_close(a.vx, b.vx, tol, &format!("{what} vx"));
    assert_close(a.vy, b.vy, tol, &format!("{what} vy"));
    assert_close(a.omega, b.omega, tol, &format!("{what} omega"));
}

/// The pose after rotating `p0` about its ICC: a rigid motion with body speed `v`
/// forward and turn rate `omega` held for `t` from `p0 = (x0, y0, θ0)`.
/// Lecture 2.2.1: ICC = (x − R sin θ, y + R cos θ), R = v/ω; the new pose is the old one
/// rotated by ωt about the ICC.
fn icc_rotation(p0: (f64, f64, f64), v: f64, omega: f64, t: f64) -> (f64, f64, f64) {
    let (x0, y0, th0) = p0;
    let r = v / omega;
    let (cx, cy) = (x0 - r * th0.sin(), y0 + r * th0.cos());
    let phi = omega * t;
    let (dx, dy) = (x0 - cx, y0 - cy);
    (
        cx + phi.cos() * dx - phi.sin() * dy,
        cy + phi.sin() * dx + phi.cos() * dy,
        th0 + phi,
    )
}

/// Exact world pose for a constant body twist (v_x, v_y, ω) held for `t` from `p0`: the
/// integral of ẋ = v_x cos θ − v_y sin θ, ẏ = v_x sin θ + v_y cos θ, θ = θ0 + ωt
/// (the SE(2) exponential written out).
fn body_twist_closed_form(p0: (f64, f64, f64), tw: Twist, t: f64) -> (f64, f64, f64) {
    let (x0, y0, th0) = p0;
    let th = th0 + tw.omega * t;
    if tw.omega == 0.0 {
        let (s, c) = th0.sin_cos();
        return (
            x0 + (tw.vx * c - tw.vy * s) * t,
            y0 + (tw.vx * s + tw.vy * c) * t,
            th0,
        );
    }
    let w = tw.omega;
    (
        x0 + (tw.vx * (th.sin() - th0.sin()) + tw.vy * (th.cos() - th0.cos())) / w,
        y0 + (-tw.vx * (th.cos() - th0.cos()) + tw.vy * (th.sin() - th0.sin())) / w,
        th,
    )
}

fn ack_state(m: &Model) -> (f64, f64, [f64; 2]) {
    match m.report() {
        DriveState::Ackermann(AckermannState {
            steer,
            steer_target,
            wheel_steer,
            ..
        }) => (steer, steer_target, wheel_steer),
        other => panic!("not an ackermann report: {other:?}"),
    }
}

fn dyn_rates(m: &Model) -> [f64; 2] {
    match m.report() {
        DriveState::DiffDynamics(DiffDynamicsState { wheel_rates, .. }) => wheel_rates,
        other => panic!("not a diff_dynamics report: {other:?}"),
    }
}

fn robot(id: &str, drive: DriveSpec, pose: Pose) -> RobotSpec {
    RobotSpec {
        id: id.to_owned(),
        drive,
        pose,
        command_timeout: None,
        server: None,
        odometry: None,
    }
}

// ---------------------------------------------------------------------------------------
// 1. Differential drive vs the lecture's closed form (**)
// ---------------------------------------------------------------------------------------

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

// ---------------------------------------------------------------------------------------
// 2. Tricycle and Ackermann
// ---------------------------------------------------------------------------------------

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

// ---------------------------------------------------------------------------------------
// 3. Omnidirectional drives
// ---------------------------------------------------------------------------------------

/// Lecture 2.2.5 (Holland): v₁ = v_x + ωR, v₂ = −v_x/2 + (√3/2)v_y + ωR,
/// v₃ = −v_x/2 − (√3/2)v_y + ωR.
fn holland(t: Twist, big_r: f64) -> [f64; 3] {
    let h = 3f64.sqrt() / 2.0;
    [
        t.vx + t.omega * big_r,
        -t.vx / 2.0 + h * t.vy + t.omega * big_r,
        -t.vx / 2.0 - h * t.vy + t.omega * big_r,
    ]
}

/// Taheri et al. 2015 (mecanum.rs doc): FL, FR, RL, RR.
fn taheri(t: Twist, l: f64) -> [f64; 4] {
    [
        t.vx - t.vy - l * t.omega,
        t.vx + t.vy + l * t.omega,
        t.vx + t.vy - l * t.omega,
        t.vx - t.vy + l * t.omega,
    ]
}

#[track_caller]
fn assert_wheels<const K: usize>(a: [f64; K], b: [f64; K], tol: f64, what: &str) {
    for (i, (x, y)) in a.iter().zip(&b).enumerate() {
        assert_close(*x, *y, tol, &format!("{what} wheel {i}"));
    }
}

fn twist_grid() -> Vec<Twist> {
    let mut v = Vec::new();
    for vx in [-0.4, -0.1, 0.0, 0.25] {
        for vy in [-0.3, 0.0, 0.15] {
            for w in [-1.0, 0.0, 0.5, 1e-9] {
                v.push(Twist::new(vx, vy, w));
            }
        }
    }
    v
}

#[test]
fn omni3_holland_table() {
    let o = Omni3(omni_p());
    let r = o.base_radius;
    let s3 = 3f64.sqrt();
    assert_wheels(
        o.wheel_speeds(Twist::new(1.0, 0.0, 0.0)),
        [1.0, -0.5, -0.5],
        1e-15,
        "(1,0,0)",
    );
    assert_wheels(
        o.wheel_speeds(Twist::new(0.0, 1.0, 0.0)),
        [0.0, s3 / 2.0, -s3 / 2.0],
        1e-15,
        "(0,1,0)",
    );
    assert_wheels(
        o.wheel_speeds(Twist::new(0.0, 0.0, 1.0)),
        [r, r, r],
        1e-15,
        "(0,0,1)",
    );
    // Lecture's inverse: v_x = (2v₁ − v₂ − v₃)/3, v_y = (v₂ − v₃)/√3, ω = (v₁+v₂+v₃)/(3R).
    let w = [0.3, -0.2, 0.7];
    let tw = o.body_twist(&w);
    assert_twist(
        tw,
        Twist::new(
            (2.0 * w[0] - w[1] - w[2]) / 3.0,
            (w[1] - w[2]) / s3,
            (w[0] + w[1] + w[2]) / (3.0 * r),
        ),
        1e-15,
        "Holland inverse",
    );
    for t in twist_grid() {
        assert_wheels(o.wheel_speeds(t), holland(t, r), 1e-15, "Holland");
    }
}

#[test]
fn omni3_and_mecanum_inverse_then_forward_is_identity() {
    let o = Omni3(omni_p());
    let me = Mecanum(mec_p());
    for t in twist_grid() {
        assert_twist(
            o.body_twist(&o.wheel_speeds(t)),
            t,
            1e-12,
            "omni3 round trip",
        );
        assert_twist(
            me.body_twist(&me.wheel_speeds(t)),
            t,
            1e-12,
            "mecanum round trip",
        );
        // Through the drive trait and the model: within limits, exact and not saturated.
        let ik: Ik<[f64; 3]> = o.inverse(&Default::default(), t);
        assert!(!ik.saturated, "{t:?}");
        assert_wheels(ik.input, holland(t, o.base_radius), 1e-15, "omni3 IK");
        assert_twist(
            o.forward(&Default::default(), &ik.input),
            t,
            1e-12,
            "omni3 FK∘IK",
        );
        let ik: Ik<[f64; 4]> = me.inverse(&Default::default(), t);
        assert!(!ik.saturated, "{t:?}");
        assert_wheels(
            ik.input,
            taheri(t, me.half_length + me.half_width),
            1e-15,
            "mecanum IK",
        );
        for spec in [DriveSpec::Omni3(omni_p()), DriveSpec::Mecanum(mec_p())] {
            let mut m = model(spec);
            assert!(!m.command(&Command::twist(t)).unwrap());
            assert_twist(m.twist(), t, 1e-12, "model twist");
        }
    }
    // Forward then inverse: omni3's 3×3 map is invertible.
    for w in [[0.3, -0.2, 0.7], [1.0, 1.0, -1.0], [0.0, 0.0, 0.0]] {
        assert_wheels(o.wheel_speeds(o.body_twist(&w)), w, 1e-12, "omni3 IK∘FK");
    }
    // Mecanum's forward is the least-squares inverse: the residual of an inconsistent
    // wheel set has no body twist.
    for w in [[0.3, -0.2, 0.7, 0.1], [1.0, 0.0, 0.0, 0.0]] {
        let back = me.wheel_speeds(me.body_twist(&w));
        let res = [
            w[0] - back[0],
            w[1] - back[1],
            w[2] - back[2],
            w[3] - back[3],
        ];
        assert_twist(
            me.body_twist(&res),
            Twist::ZERO,
            1e-12,
            "least-squares residual",
        );
    }
}

#[test]
fn mecanum_table() {
    let me = Mecanum(mec_p());
    let l = me.half_length + me.half_width;
    assert_wheels(
        me.wheel_speeds(Twist::new(1.0, 0.0, 0.0)),
        [1.0, 1.0, 1.0, 1.0],
        1e-15,
        "pure vx",
    );
    assert_wheels(
        me.wheel_speeds(Twist::new(0.0, 1.0, 0.0)),
        [-1.0, 1.0, 1.0, -1.0],
        1e-15,
        "pure vy",
    );
    assert_wheels(
        me.wheel_speeds(Twist::new(0.0, 0.0, 1.0)),
        [-l, l, -l, l],
        1e-15,
        "pure ω",
    );
    // Forward of the doc comment: v_x = Σ/4, v_y = (−FL+FR+RL−RR)/4, ω = (−FL+FR−RL+RR)/(4(l_x+l_y)).
    let w = [0.4, -0.1, 0.25, 0.9];
    assert_twist(
        me.body_twist(&w),
        Twist::new(
            (w[0] + w[1] + w[2] + w[3]) / 4.0,
            (-w[0] + w[1] + w[2] - w[3]) / 4.0,
            (-w[0] + w[1] - w[2] + w[3]) / (4.0 * l),
        ),
        1e-15,
        "mecanum forward",
    );
}

#[test]
fn omni_constant_body_twist_integrates_exactly() {
    let p0 = (0.5, 1.0, -0.3);
    let twists = [
        Twist::new(0.3, -0.2, 0.7),
        Twist::new(-0.1, 0.4, -1.3),
        Twist::new(0.2, 0.3, 0.0),
        Twist::new(0.0, 0.0, 2.0),
    ];
    for tw in twists {
        let omni = holland(tw, omni_p().base_radius);
        let mec = taheri(tw, mec_p().half_length + mec_p().half_width);
        for (spec, cmd) in [
            (DriveSpec::Omni3(omni_p()), Command::Omni3 { wheels: omni }),
            (
                DriveSpec::Mecanum(mec_p()),
                Command::Mecanum { wheels: mec },
            ),
        ] {
            let mut m = model(spec);
            m.command(&cmd).unwrap();
            let mut pose = iso(p0.0, p0.1, p0.2);
            for k in 1..=2000 {
                m.step(&mut pose, DT);
                if k % 100 == 0 {
                    let t = k as f64 * DT;
                    assert_pose(
                        &pose,
                        body_twist_closed_form(p0, tw, t),
                        1e-9,
                        &format!("{spec:?} {tw:?} t={t}"),
                    );
                }
            }
        }
        // One big step of se2::exp is the same closed form.
        let mut pose = iso(p0.0, p0.1, p0.2);
        se2::compose(&mut pose, &se2::exp(tw, 3.7));
        assert_pose(
            &pose,
            body_twist_closed_form(p0, tw, 3.7),
            1e-12,
            "se2::exp one step",
        );
    }
}

// ---------------------------------------------------------------------------------------
// 4. Differential drive dynamics
// ---------------------------------------------------------------------------------------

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

// ---------------------------------------------------------------------------------------
// 5. Inverse kinematics: clamping and reporting; rejected commands
// ---------------------------------------------------------------------------------------

#[test]
fn lateral_twist_on_a_non_holonomic_robot_is_saturated() {
    let want = Twist::new(0.3, 0.2, 0.1);
    let keep = Twist::new(0.3, 0.0, 0.1);
    let ik = Differential(diff_p()).inverse(&Default::default(), want);
    assert!(ik.saturated);
    assert_eq!(ik.achieved.vy, 0.0);
    assert_twist(ik.achieved, keep, 1e-12, "differential");
    let d = diff_p().wheel_separation;
    assert_close(ik.input.left, 0.3 - 0.1 * d / 2.0, 1e-15, "v_L");
    assert_close(ik.input.right, 0.3 + 0.1 * d / 2.0, 1e-15, "v_R");

    let ik = DiffDynamics(dyn_p()).inverse(&Default::default(), want);
    assert!(ik.saturated);
    assert_eq!(ik.achieved.vy, 0.0);
    assert_twist(ik.achieved, keep, 1e-12, "diff_dynamics");

    let ik = Synchronous(sync_p()).inverse(&Default::default(), want);
    assert!(ik.saturated);
    assert_eq!(ik.achieved.vy, 0.0);
    assert_twist(ik.achieved, keep, 1e-12, "synchronous");

    let ik = Tricycle(tri_p()).inverse(&Default::default(), want);
    assert!(ik.saturated);
    assert_eq!(ik.achieved.vy, 0.0);
    assert_twist(ik.achieved, keep, 1e-12, "tricycle");
    // v_p cos α = v_x, (v_p/d) sin α = ω
    let dt = tri_p().wheelbase;
    assert_close(ik.input.steer, (0.1 * dt).atan2(0.3), 1e-15, "tricycle α");
    assert_close(ik.input.v, 0.3f64.hypot(0.1 * dt), 1e-15, "tricycle v_p");

    let ik = Ackermann(ack_p()).inverse(&Default::default(), want);
    assert!(ik.saturated);
    assert_eq!(ik.achieved.vy, 0.0);
    assert_twist(ik.achieved, keep, 1e-12, "ackermann");

    for spec in &all_specs()[..5] {
        let mut m = model(*spec);
        assert!(
            m.command(&Command::twist(want)).unwrap(),
            "{spec:?} did not report saturation"
        );
        // Without the lateral part the same twist is reachable.
        assert!(
            !m.command(&Command::twist(keep)).unwrap(),
            "{spec:?} saturated a feasible twist"
        );
    }
    // The holonomic drives take it as is.
    for spec in &all_specs()[5..] {
        let mut m = model(*spec);
        assert!(!m.command(&Command::twist(want)).unwrap());
        assert_twist(m.twist(), want, 1e-12, "holonomic");
    }
}

#[test]
fn over_limit_twists_are_scaled_into_the_limits() {
    // Differential: scale both wheels by the same factor, keeping the curvature.
    let dd = Differential(diff_p());
    let d = dd.wheel_separation;
    for want in [
        Twist::new(2.0, 0.0, 0.0),
        Twist::new(1.0, 0.0, 5.0),
        Twist::new(-0.9, 0.0, -4.0),
        Twist::new(0.0, 0.0, 20.0),
    ] {
        let (vl, vr) = (
            want.vx - want.omega * d / 2.0,
            want.vx + want.omega * d / 2.0,
        );
        let k = dd.max_wheel_speed / vl.abs().max(vr.abs());
        assert!(k < 1.0);
        let ik = dd.inverse(&Default::default(), want);
        assert!(ik.saturated);
        assert_close(ik.input.left, k * vl, 1e-12, "scaled v_L");
        assert_close(ik.input.right, k * vr, 1e-12, "scaled v_R");
        assert_close(
            ik.input.left.abs().max(ik.input.right.abs()),
            dd.max_wheel_speed,
            1e-12,
            "at the limit",
        );
        assert_twist(
            ik.achieved,
            Twist::new(k * want.vx, 0.0, k * want.omega),
            1e-12,
            "differential scaled",
        );
    }
    // Diff dynamics: steady torques K·v/r scaled into max_torque.
    let dm = DiffDynamics(dyn_p());
    let want = Twist::new(5.0, 0.0, 1.0);
    let ik = dm.inverse(&Default::default(), want);
    assert!(ik.saturated);
    let (kk, r, sep) = (dm.friction, dm.wheel_radius, dm.wheel_separation);
    let tl = kk * (want.vx - want.omega * sep / 2.0) / r;
    let tr = kk * (want.vx + want.omega * sep / 2.0) / r;
    let k = dm.max_torque / tl.abs().max(tr.abs());
    assert_close(ik.input.left, k * tl, 1e-12, "τ_L");
    assert_close(ik.input.right, k * tr, 1e-12, "τ_R");
    assert_twist(
        ik.achieved,
        Twist::new(k * want.vx, 0.0, k * want.omega),
        1e-12,
        "diff_dynamics scaled",
    );
    // Synchronous: v and ω have separate limits; one factor scales both so that the
    // path keeps its curvature.
    let sy = Synchronous(sync_p());
    let want = Twist::new(-3.0, 0.0, 7.0);
    let ik = sy.inverse(&Default::default(), want);
    assert!(ik.saturated);
    let k = (want.vx.abs() / sy.max_speed).max(want.omega.abs() / sy.max_steer_rate);
    assert_close(ik.input.v, want.vx / k, 1e-12, "v");
    assert_close(ik.input.omega, want.omega / k, 1e-12, "ω");
    assert!(ik.input.v.abs() <= sy.max_speed && ik.input.omega.abs() <= sy.max_steer_rate);
    assert_close(
        ik.input.omega / ik.input.v,
        want.omega / want.vx,
        1e-12,
        "curvature",
    );
    // Tricycle with a steering limit: keep v_x, turn as tightly as α_max allows.
    let tri = Tricycle(TricycleParams {
        max_steer_angle: 0.8,
        ..tri_p()
    });
    let ik = tri.inverse(&Default::default(), Twist::new(0.5, 0.0, 2.0));
    assert!(ik.saturated);
    assert_eq!(ik.input.steer, 0.8);
    assert_twist(
        ik.achieved,
        Twist::new(0.5, 0.0, 0.5 * 0.8f64.tan() / tri.wheelbase),
        1e-12,
        "tricycle α-limited",
    );
    // Tricycle speed limit: v_p clamped, α (so the curvature) kept.
    let tri = Tricycle(tri_p());
    let want = Twist::new(0.5, 0.0, 5.0);
    let ik = tri.inverse(&Default::default(), want);
    assert!(ik.saturated);
    assert_close(ik.input.v.abs(), tri.max_speed, 1e-15, "v_p at the limit");
    assert_close(
        ik.achieved.omega / ik.achieved.vx,
        want.omega / want.vx,
        1e-12,
        "curvature kept",
    );
    // Reverse within the limits is exact.
    let want = Twist::new(-0.5, 0.0, 0.3);
    let ik = tri.inverse(&Default::default(), want);
    assert!(!ik.saturated);
    assert_twist(ik.achieved, want, 1e-12, "tricycle reverse");
    assert!(ik.input.v < 0.0);
    // Ackermann: same, with α_max = 0.6.
    let ack = Ackermann(ack_p());
    let ik = ack.inverse(&Default::default(), Twist::new(-0.5, 0.0, 3.0));
    assert!(ik.saturated);
    assert_twist(
        ik.achieved,
        Twist::new(-0.5, 0.0, 0.5 * 0.6f64.tan() / ack.wheelbase),
        1e-12,
        "ackermann α-limited",
    );
    // Omni3 and mecanum: all wheels scaled by one factor, so the twist direction holds.
    let o = Omni3(omni_p());
    let me = Mecanum(mec_p());
    for want in [
        Twist::new(3.0, -1.0, 2.0),
        Twist::new(0.0, 5.0, 0.0),
        Twist::new(0.1, 0.0, 30.0),
    ] {
        let wh = holland(want, o.base_radius);
        let k = o.max_wheel_speed / wh.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let ik = o.inverse(&Default::default(), want);
        assert!(ik.saturated && k < 1.0);
        assert_wheels(ik.input, wh.map(|x| k * x), 1e-12, "omni3 scaled");
        assert_twist(
            ik.achieved,
            Twist::new(k * want.vx, k * want.vy, k * want.omega),
            1e-12,
            "omni3 scaled twist",
        );
        let wm = taheri(want, me.half_length + me.half_width);
        let k = me.max_wheel_speed / wm.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let ik = me.inverse(&Default::default(), want);
        assert!(ik.saturated && k < 1.0);
        assert_wheels(ik.input, wm.map(|x| k * x), 1e-12, "mecanum scaled");
        assert_twist(
            ik.achieved,
            Twist::new(k * want.vx, k * want.vy, k * want.omega),
            1e-12,
            "mecanum scaled twist",
        );
    }
}

fn native_commands() -> Vec<Command> {
    vec![
        Command::Wheels {
            left: 0.1,
            right: 0.2,
        },
        Command::Torques {
            left: 0.1,
            right: 0.2,
        },
        Command::Synchronous { v: 0.1, omega: 0.2 },
        Command::Tricycle { v: 0.1, steer: 0.2 },
        Command::Ackermann { v: 0.1, steer: 0.2 },
        Command::AckermannRate {
            v: 0.1,
            steer_rate: 0.2,
        },
        Command::Omni3 {
            wheels: [0.1, 0.2, 0.3],
        },
        Command::Mecanum {
            wheels: [0.1, 0.2, 0.3, 0.4],
        },
    ]
}

#[test]
fn native_commands_of_another_drive_are_wrong_drive() {
    for spec in all_specs() {
        for cmd in native_commands() {
            let mut m = model(spec);
            let res = m.command(&cmd);
            if cmd.drive_kind() == Some(spec.kind()) {
                assert_eq!(res, Ok(false), "{cmd:?} on {spec:?}");
            } else {
                assert_eq!(
                    res.unwrap_err().code,
                    ErrorCode::WrongDrive,
                    "{cmd:?} on {spec:?}"
                );
                assert_eq!(m, model(spec), "a rejected command changed the model");
            }
        }
        let mut m = model(spec);
        assert_eq!(m.command(&Command::Stop {}), Ok(false));
        assert_eq!(m.kind(), spec.kind());
        assert_eq!(m.spec(), spec);
    }
}

#[test]
fn native_commands_beyond_the_limits_are_out_of_range() {
    let cases: [(DriveSpec, Command, Command); 12] = [
        // (spec, at the limit: accepted, beyond it: rejected)
        (
            DriveSpec::Differential(diff_p()),
            Command::Wheels {
                left: -1.0,
                right: 1.0,
            },
            Command::Wheels {
                left: 0.5,
                right: 1.0001,
            },
        ),
        (
            DriveSpec::Differential(diff_p()),
            Command::Wheels {
                left: -1.0,
                right: 1.0,
            },
            Command::Wheels {
                left: -1.5,
                right: 0.0,
            },
        ),
        (
            DriveSpec::DiffDynamics(dyn_p()),
            Command::Torques {
                left: 2.0,
                right: -2.0,
            },
            Command::Torques {
                left: 2.1,
                right: 0.0,
            },
        ),
        (
            DriveSpec::Synchronous(sync_p()),
            Command::Synchronous {
                v: 1.0,
                omega: -2.0,
            },
            Command::Synchronous { v: 1.2, omega: 0.0 },
        ),
        (
            DriveSpec::Synchronous(sync_p()),
            Command::Synchronous {
                v: 1.0,
                omega: -2.0,
            },
            Command::Synchronous {
                v: 0.0,
                omega: -2.5,
            },
        ),
        (
            DriveSpec::Tricycle(TricycleParams {
                max_steer_angle: 1.0,
                ..tri_p()
            }),
            Command::Tricycle {
                v: -1.0,
                steer: 1.0,
            },
            Command::Tricycle {
                v: 0.5,
                steer: 1.01,
            },
        ),
        (
            DriveSpec::Tricycle(tri_p()),
            Command::Tricycle {
                v: -1.0,
                steer: -FRAC_PI_2,
            },
            Command::Tricycle {
                v: 1.01,
                steer: 0.0,
            },
        ),
        (
            DriveSpec::Ackermann(ack_p()),
            Command::Ackermann {
                v: 1.5,
                steer: -0.6,
            },
            Command::Ackermann {
                v: 0.5,
                steer: -0.61,
            },
        ),
        (
            DriveSpec::Ackermann(ack_p()),
            Command::Ackermann {
                v: 1.5,
                steer: -0.6,
            },
            Command::Ackermann { v: 1.6, steer: 0.0 },
        ),
        (
            DriveSpec::Ackermann(ack_p()),
            Command::AckermannRate {
                v: -1.5,
                steer_rate: 1.0,
            },
            Command::AckermannRate {
                v: 0.0,
                steer_rate: 1.2,
            },
        ),
        (
            DriveSpec::Omni3(omni_p()),
            Command::Omni3 {
                wheels: [1.0, -1.0, 0.0],
            },
            Command::Omni3 {
                wheels: [0.0, 0.0, -1.1],
            },
        ),
        (
            DriveSpec::Mecanum(mec_p()),
            Command::Mecanum {
                wheels: [2.0, -2.0, 0.0, 1.0],
            },
            Command::Mecanum {
                wheels: [0.0, 0.0, 0.0, 2.5],
            },
        ),
    ];
    for (spec, ok, bad) in cases {
        let mut m = model(spec);
        assert_eq!(m.command(&ok), Ok(false), "{ok:?} at the limit of {spec:?}");
        let before = m;
        assert_eq!(
            m.command(&bad).unwrap_err().code,
            ErrorCode::OutOfRange,
            "{bad:?} on {spec:?}"
        );
        assert_eq!(m, before, "a rejected command changed the inputs");
    }
    // Non-finite native inputs are NonFinite.
    let mut m = model(DriveSpec::Differential(diff_p()));
    assert_eq!(
        m.command(&Command::Wheels {
            left: f64::NAN,
            right: 0.0
        })
        .unwrap_err()
        .code,
        ErrorCode::NonFinite
    );
    let mut m = model(DriveSpec::Ackermann(ack_p()));
    assert_eq!(
        m.command(&Command::Ackermann {
            v: f64::INFINITY,
            steer: 0.0
        })
        .unwrap_err()
        .code,
        ErrorCode::NonFinite
    );
    // Through the world, same codes; unknown robots are UnknownRobot.
    let mut w = World::new();
    w.spawn(
        vec![robot("a", DriveSpec::Ackermann(ack_p()), Pose::default())],
        0.0,
        0.0,
    )
    .unwrap();
    assert_eq!(
        w.command(
            "a",
            &Command::Wheels {
                left: 0.0,
                right: 0.0
            },
            0.0
        )
        .unwrap_err()
        .code,
        ErrorCode::WrongDrive
    );
    assert_eq!(
        w.command("a", &Command::Ackermann { v: 0.0, steer: 1.0 }, 0.0)
            .unwrap_err()
            .code,
        ErrorCode::OutOfRange
    );
    assert_eq!(
        w.command("b", &Command::Stop {}, 0.0).unwrap_err().code,
        ErrorCode::UnknownRobot
    );
}

/// `Model::command` rejects a non-finite native command, but a non-finite `twist` goes
/// straight into inverse kinematics. The wire decoder filters NaN before it gets here,
/// yet the core's own API should be as strict for `twist` as it is for native commands.
///
/// Today `Slot::command` (sim/src/drive/mod.rs) passes the twist to `inverse`
/// unchecked: the command returns `Ok(false)` (not even `saturated`, since `f64::max`
/// drops the NaN in `Ik::new`), and the next step turns the pose into NaN.
#[test]

fn non_finite_twist_is_rejected_like_a_native_command() {
    let mut failures = Vec::new();
    for spec in all_specs() {
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut m = model(spec);
            let res = m.command(&Command::Twist {
                vx: bad,
                vy: 0.0,
                omega: 0.0,
            });
            let mut pose = origin();
            m.step(&mut pose, DT);
            let finite = pose.translation.vector.iter().all(|x| x.is_finite());
            if res.as_ref().map_err(|e| e.code) != Err(ErrorCode::NonFinite) || !finite {
                failures.push(format!(
                    "{} vx={bad}: {res:?}, pose after one step ({}, {}, {})",
                    spec.kind(),
                    pose.translation.x,
                    pose.translation.y,
                    pose.rotation.angle()
                ));
            }
        }
    }
    assert!(
        failures.is_empty(),
        "non-finite twists accepted:\n{}",
        failures.join("\n")
    );
    let mut w = World::new();
    w.spawn(
        vec![robot(
            "r",
            DriveSpec::Differential(diff_p()),
            Pose::default(),
        )],
        0.0,
        0.0,
    )
    .unwrap();
    let res = w.command(
        "r",
        &Command::Twist {
            vx: 0.0,
            vy: 0.0,
            omega: f64::NAN,
        },
        0.0,
    );
    assert_eq!(res.map_err(|e| e.code), Err(ErrorCode::NonFinite));
}

// ---------------------------------------------------------------------------------------
// 6. World
// ---------------------------------------------------------------------------------------

#[test]
fn spawn_batches_are_atomic() {
    let ok = |id: &str| {
        robot(
            id,
            DriveSpec::Differential(diff_p()),
            Pose::new(1.0, 2.0, 0.3),
        )
    };
    let bad_params = robot(
        "bad",
        DriveSpec::Differential(DifferentialParams {
            wheel_radius: -0.1,
            ..diff_p()
        }),
        Pose::default(),
    );
    let bad_pose = robot(
        "bp",
        DriveSpec::Omni3(omni_p()),
        Pose::new(f64::NAN, 0.0, 0.0),
    );
    let bad_id = robot("no/slash", DriveSpec::Omni3(omni_p()), Pose::default());
    let mut w = World::new();
    let cases = [
        (
            vec![ok("a"), bad_params.clone(), ok("b")],
            ErrorCode::OutOfRange,
        ),
        (vec![ok("a"), ok("b"), bad_pose], ErrorCode::NonFinite),
        (vec![bad_id, ok("a")], ErrorCode::InvalidId),
        (vec![ok("a"), ok("b"), ok("a")], ErrorCode::DuplicateId),
    ];
    for (batch, code) in cases {
        assert_eq!(
            w.spawn(batch.clone(), 0.0, 0.0).unwrap_err().code,
            code,
            "{batch:?}"
        );
        assert_eq!(w.check_spawn(&batch).unwrap_err().code, code);
        assert!(w.is_empty(), "a failed batch spawned something");
        assert!(!w.contains("a") && !w.contains("b"));
    }
    let hs = w.spawn(vec![ok("a"), ok("b")], 0.0, 0.0).unwrap();
    assert_eq!(hs.len(), 2);
    assert_eq!(w.len(), 2);
    // A batch clashing with a robot already in the world spawns nothing either.
    assert_eq!(
        w.spawn(vec![ok("c"), ok("a")], 0.0, 0.0).unwrap_err().code,
        ErrorCode::DuplicateId
    );
    assert_eq!(w.len(), 2);
    assert!(!w.contains("c"));
    assert_eq!(w.handle("a"), Some(hs[0]));
    assert_eq!(w.spec(hs[1]).unwrap().id, "b");
}

#[test]
fn despawn_invalidates_the_handle_and_keeps_the_others() {
    let mut w = World::new();
    let specs: Vec<_> = ["a", "b", "c", "d"]
        .iter()
        .enumerate()
        .map(|(i, id)| {
            robot(
                id,
                all_specs()[i],
                Pose::new(i as f64, -(i as f64), 0.1 * i as f64),
            )
        })
        .collect();
    let hs = w.spawn(specs.clone(), 0.0, 0.0).unwrap();
    assert_eq!(w.despawn("a"), Some(specs[0].clone()));
    assert_eq!(w.despawn("a"), None);
    assert_eq!(w.despawn("zz"), None);
    assert!(w.robot(hs[0]).is_none());
    assert!(w.spec(hs[0]).is_none());
    assert!(w.handle("a").is_none() && w.state("a").is_none());
    assert_eq!(
        w.command("a", &Command::Stop {}, 0.0).unwrap_err().code,
        ErrorCode::UnknownRobot
    );
    assert!(!w.stop("a"));
    // The others keep their handles, specs and poses (storage was compacted).
    for (i, h) in hs.iter().enumerate().skip(1) {
        assert_eq!(w.spec(*h).unwrap(), specs[i]);
        assert_eq!(*w.pose(*h).unwrap(), specs[i].pose.to_isometry());
        assert_eq!(w.handle(&specs[i].id), Some(*h));
    }
    assert_eq!(w.len(), 3);
    // Respawning the id gives a new handle; the old one stays dead.
    let h2 = w.spawn(vec![specs[0].clone()], 0.0, 0.0).unwrap()[0];
    assert_ne!(h2, hs[0]);
    assert!(w.robot(hs[0]).is_none());
    assert_eq!(w.spec(h2).unwrap(), specs[0]);
    // Despawn from the middle, then check again.
    w.despawn("c");
    for (h, s) in [(hs[1], &specs[1]), (hs[3], &specs[3]), (h2, &specs[0])] {
        assert_eq!(&w.spec(h).unwrap(), s);
        assert_eq!(w.robot(h).unwrap().model, model(s.drive));
    }
    assert!(w.robot(hs[2]).is_none());
}

fn fleet() -> Vec<(RobotSpec, Command, Command)> {
    let mut out = Vec::new();
    let first = [
        Command::Wheels {
            left: 0.3,
            right: 0.7,
        },
        Command::Torques {
            left: 0.5,
            right: 0.9,
        },
        Command::Synchronous {
            v: 0.6,
            omega: -0.4,
        },
        Command::Tricycle { v: 0.8, steer: 0.5 },
        Command::Ackermann {
            v: 1.1,
            steer: -0.45,
        },
        Command::Omni3 {
            wheels: [0.3, -0.6, 0.2],
        },
        Command::Mecanum {
            wheels: [0.5, 1.5, -0.2, 0.9],
        },
    ];
    let second = [
        Command::twist(Twist::new(0.2, 0.0, 1.5)),
        Command::twist(Twist::new(-0.3, 0.0, 0.2)),
        Command::twist(Twist::new(0.5, 0.1, 3.0)),
        Command::Stop {},
        Command::AckermannRate {
            v: -0.9,
            steer_rate: 0.8,
        },
        Command::twist(Twist::new(0.1, 0.2, -0.7)),
        Command::Stop {},
    ];
    for copy in 0..3 {
        for (i, spec) in all_specs().into_iter().enumerate() {
            let id = format!("{}-{copy}", spec.kind());
            let f = copy as f64;
            let pose = Pose::new(
                f - 1.3 * i as f64,
                0.7 * f + 0.2 * i as f64,
                0.9 * f - 0.4 * i as f64,
            );
            out.push((robot(&id, spec, pose), first[i], second[i]));
        }
    }
    out
}

fn pose_bits(p: &Isometry2<f64>) -> [u64; 4] {
    [
        p.translation.x.to_bits(),
        p.translation.y.to_bits(),
        p.rotation.re.to_bits(),
        p.rotation.im.to_bits(),
    ]
}

#[test]
fn stepping_is_bit_identical_however_the_fleet_is_split() {
    let fleet = fleet();
    let mut one = World::new();
    let mut even = World::new();
    let mut odd = World::new();
    one.spawn(fleet.iter().map(|f| f.0.clone()).collect(), 0.0, 0.0)
        .unwrap();
    even.spawn(
        fleet.iter().step_by(2).rev().map(|f| f.0.clone()).collect(),
        0.0,
        0.0,
    )
    .unwrap();
    odd.spawn(
        fleet
            .iter()
            .skip(1)
            .step_by(2)
            .map(|f| f.0.clone())
            .collect(),
        0.0,
        0.0,
    )
    .unwrap();
    // And each robot alone, through `Model::step`.
    let mut solo: Vec<(Model, Isometry2<f64>)> = fleet
        .iter()
        .map(|f| (model(f.0.drive), f.0.pose.to_isometry()))
        .collect();
    let which = |i: usize| if i % 2 == 0 { 0 } else { 1 };
    for phase in 0..2 {
        for (i, (spec, a, b)) in fleet.iter().enumerate() {
            let cmd = if phase == 0 { a } else { b };
            // Robots despawned after phase 0 get no more commands.
            if one.contains(&spec.id) {
                one.command(&spec.id, cmd, 0.0).unwrap();
            }
            let other = if which(i) == 0 { &mut even } else { &mut odd };
            if other.contains(&spec.id) {
                other.command(&spec.id, cmd, 0.0).unwrap();
            }
            solo[i].0.command(cmd).unwrap();
        }
        for _ in 0..400 {
            one.step(DT);
            even.step(DT);
            odd.step(DT);
            for (m, p) in &mut solo {
                m.step(p, DT);
            }
        }
        if phase == 0 {
            // Removing a robot reorders storage; nobody else may notice.
            one.despawn(&fleet[3].0.id);
            even.despawn(&fleet[2].0.id);
        }
    }
    let mut compared = 0;
    for (i, (spec, _, _)) in fleet.iter().enumerate() {
        let Some(h) = one.handle(&spec.id) else {
            continue;
        };
        let other = [&even, &odd][which(i)];
        let Some(h2) = other.handle(&spec.id) else {
            continue;
        };
        let (r1, r2) = (one.robot(h).unwrap(), other.robot(h2).unwrap());
        let (p1, p2) = (one.pose(h).unwrap(), other.pose(h2).unwrap());
        assert_eq!(
            pose_bits(p1),
            pose_bits(p2),
            "{} differs between worlds",
            spec.id
        );
        // Poses match the lone model bit for bit, also where the world composed a cached
        // steady displacement instead of calling the model.
        assert_eq!(
            pose_bits(p1),
            pose_bits(&solo[i].1),
            "{} differs from the lone model",
            spec.id
        );
        assert_eq!(r1.model, r2.model);
        assert_eq!(one.state(&spec.id), other.state(&spec.id));
        // The world rolls a steady robot's wheel angles once, by rate × elapsed time,
        // where the lone model adds them step by step: equal to rounding.
        let (world_state, solo_twist) = (one.state(&spec.id).unwrap(), solo[i].0.twist());
        assert_eq!(world_state.twist, solo_twist, "{}", spec.id);
        let (a, b) = (
            serde_json::to_value(world_state.drive).unwrap(),
            serde_json::to_value(solo[i].0.report()).unwrap(),
        );
        assert_close_json(&a, &b, &spec.id);
        assert!(p1.translation.vector.iter().all(|x| x.is_finite()));
        compared += 1;
    }
    assert_eq!(compared, fleet.len() - 2);
    // Something actually moved.
    assert!(fleet
        .iter()
        .filter_map(|f| one.state(&f.0.id))
        .all(|s| s.pose != f_pose(&fleet, &s.id)));
}

/// Equal JSON structure, numbers within 1e-9 (relative to their size).
fn assert_close_json(a: &serde_json::Value, b: &serde_json::Value, what: &str) {
    use serde_json::Value;
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            assert!(
                (x - y).abs() <= 1e-9 * (1.0 + x.abs()),
                "{what}: {x} vs {y}"
            );
        }
        (Value::Array(x), Value::Array(y)) => {
            assert_eq!(x.len(), y.len(), "{what}");
            x.iter()
                .zip(y)
                .for_each(|(x, y)| assert_close_json(x, y, what));
        }
        (Value::Object(x), Value::Object(y)) => {
            assert_eq!(
                x.keys().collect::<Vec<_>>(),
                y.keys().collect::<Vec<_>>(),
                "{what}"
            );
            x.iter()
                .zip(y)
                .for_each(|((_, x), (_, y))| assert_close_json(x, y, what));
        }
        _ => assert_eq!(a, b, "{what}"),
    }
}

fn f_pose(fleet: &[(RobotSpec, Command, Command)], id: &str) -> Pose {
    fleet.iter().find(|f| f.0.id == id).unwrap().0.pose
}

#[test]
fn reset_restores_spawn_poses_and_rest() {
    let fleet = fleet();
    let mut w = World::new();
    w.spawn(fleet.iter().map(|f| f.0.clone()).collect(), 0.0, 0.0)
        .unwrap();
    for (spec, a, _) in &fleet {
        w.command(&spec.id, a, 0.0).unwrap();
    }
    for _ in 0..123 {
        w.step(DT);
    }
    assert!(w.time() > 1.0 && w.steps() == 123);
    w.reset(5.0);
    assert_eq!(w.time(), 0.0);
    assert_eq!(w.steps(), 0);
    for (spec, _, _) in &fleet {
        let h = w.handle(&spec.id).unwrap();
        let r = w.robot(h).unwrap();
        assert_eq!(*w.pose(h).unwrap(), spec.pose.to_isometry(), "{}", spec.id);
        assert_eq!(r.model, model(spec.drive), "{} not at rest", spec.id);
        assert_eq!(r.model.twist(), Twist::ZERO);
        assert!(!r.saturated);
        assert_eq!(r.cmd_stamp, 5.0);
    }
    // Reset then the same commands again: the same trajectory, bit for bit.
    let mut fresh = World::new();
    fresh
        .spawn(fleet.iter().map(|f| f.0.clone()).collect(), 0.0, 0.0)
        .unwrap();
    for (spec, a, _) in &fleet {
        w.command(&spec.id, a, 0.0).unwrap();
        fresh.command(&spec.id, a, 0.0).unwrap();
    }
    for _ in 0..50 {
        w.step(DT);
        fresh.step(DT);
    }
    for (spec, _, _) in &fleet {
        let a = *w.pose(w.handle(&spec.id).unwrap()).unwrap();
        let b = *fresh.pose(fresh.handle(&spec.id).unwrap()).unwrap();
        assert_eq!(pose_bits(&a), pose_bits(&b));
    }
}

#[test]
fn held_inputs_make_every_drive_steady_and_the_cached_step_is_the_models() {
    // Kinematic drives are steady from their first step; Ackermann once α reaches its
    // set-point; the torque-driven drive once its wheel rates reach their fixed point in
    // floating point (≈ 30 time constants). From then on the world composes a cached
    // displacement, which must be exactly the model's own step.
    let fleet = fleet();
    for (spec, a, _) in &fleet {
        let mut m = model(spec.drive);
        m.command(a).unwrap();
        let mut pose = spec.pose.to_isometry();
        let mut steps = 0;
        while m.steady_delta(DT).is_none() {
            m.step(&mut pose, DT);
            steps += 1;
            assert!(steps < 20_000, "{} never settles", spec.id);
        }
        let delta = m.steady_delta(DT).unwrap();
        for _ in 0..100 {
            let mut cached = pose;
            fleetsim_sim::se2::compose(&mut cached, &delta);
            m.step(&mut pose, DT);
            assert_eq!(pose_bits(&cached), pose_bits(&pose), "{}", spec.id);
            assert!(
                m.steady_delta(DT).is_some(),
                "{} left its steady state",
                spec.id
            );
        }
    }
}

#[test]
fn many_steps_at_once_are_bit_identical_to_single_steps() {
    // More robots than one parallel run, every drive type, and every fifth robot with
    // noisy, slipping odometry, so that every store and the encoders take part.
    let specs: Vec<RobotSpec> = (0..5000)
        .map(|i| {
            let mut s = robot(
                &format!("r{i}"),
                all_specs()[i % 7],
                Pose::new(0.1 * i as f64, -0.05 * i as f64, 0.001 * i as f64),
            );
            if i % 5 == 0 {
                s.odometry = Some(fleetsim_proto::OdometrySpec {
                    noise: 1e-4,
                    slip_accel: 0.01,
                    slip_lateral: 0.02,
                    radius_error: vec![0.01],
                    ..Default::default()
                });
            }
            s
        })
        .collect();
    let (mut one, mut many) = (World::with_seed(7), World::with_seed(7));
    one.spawn(specs.clone(), 0.0, 0.0).unwrap();
    many.spawn(specs.clone(), 0.0, 0.0).unwrap();
    // New commands each phase: steering moves, torque-driven wheels accelerate, and
    // robots settle into steady motion part way through a batch.
    for (phase, batches) in [[1u64, 37, 262], [300, 0, 0], [5, 5, 290]]
        .iter()
        .enumerate()
    {
        for (i, s) in specs.iter().enumerate() {
            let k = phase as f64 + 1e-3 * i as f64;
            let cmd = Command::twist(Twist::new(0.3 - 0.1 * k.sin(), 0.05, 0.4 * k.cos()));
            one.command(&s.id, &cmd, 0.0).unwrap();
            many.command(&s.id, &cmd, 0.0).unwrap();
        }
        for _ in 0..300 {
            one.step(DT);
        }
        for &n in batches {
            many.step_many(DT, n);
        }
        assert_eq!(one.steps(), many.steps());
        assert_eq!(one.time().to_bits(), many.time().to_bits());
        for s in &specs {
            let (a, b) = (one.handle(&s.id).unwrap(), many.handle(&s.id).unwrap());
            assert_eq!(
                pose_bits(one.pose(a).unwrap()),
                pose_bits(many.pose(b).unwrap()),
                "{} in phase {phase}",
                s.id
            );
        }
        assert_eq!(one.states(), many.states());
        assert_eq!(one.odom_states(), many.odom_states());
    }
}
