//! What the drive-model tests share: the parameters of every drive, pose and twist
//! assertions, closed forms (ICC rotation, constant body twist) and the omnidirectional
//! drives' wheel tables. Included by each test file with `mod common;`.

#![allow(dead_code, unused_imports, clippy::unwrap_used)]

pub use fleetsim_proto::drive::{AckermannState, DiffDynamicsState, DifferentialState};
pub use fleetsim_proto::spec::{
    AckermannParams, DiffDynamicsParams, DifferentialParams, MecanumParams, Omni3Params,
    SynchronousParams, TricycleParams,
};
pub use fleetsim_proto::{Command, DriveSpec, DriveState, ErrorCode, Pose, RobotSpec, Twist};
pub use fleetsim_sim::drive::{
    Ackermann, DiffDynamics, Differential, Mecanum, Omni3, Synchronous, Tricycle,
};
pub use fleetsim_sim::{se2, DriveModel, Ik, Model, World};
pub use nalgebra::Isometry2;
pub use std::f64::consts::{FRAC_PI_2, PI, TAU};

pub const DT: f64 = 0.01;

pub const N: usize = 10_000;

pub fn diff_p() -> DifferentialParams {
    DifferentialParams {
        wheel_separation: 0.4,
        wheel_radius: 0.05,
        max_wheel_speed: 1.0,
    }
}

pub fn dyn_p() -> DiffDynamicsParams {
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

pub fn sync_p() -> SynchronousParams {
    SynchronousParams {
        wheel_radius: 0.05,
        max_speed: 1.0,
        max_steer_rate: 2.0,
    }
}

pub fn tri_p() -> TricycleParams {
    TricycleParams {
        wheelbase: 0.6,
        wheel_radius: 0.1,
        max_speed: 1.0,
        max_steer_angle: FRAC_PI_2,
        rear_track: None,
    }
}

pub fn ack_p() -> AckermannParams {
    AckermannParams {
        wheelbase: 0.5,
        track: 0.3,
        wheel_radius: 0.08,
        max_speed: 1.5,
        max_steer_angle: 0.6,
        max_steer_rate: 1.0,
    }
}

pub fn omni_p() -> Omni3Params {
    Omni3Params {
        wheel_radius: 0.05,
        base_radius: 0.2,
        max_wheel_speed: 1.0,
    }
}

pub fn mec_p() -> MecanumParams {
    MecanumParams {
        wheel_radius: 0.05,
        half_length: 0.2,
        half_width: 0.15,
        max_wheel_speed: 2.0,
    }
}

pub fn all_specs() -> [DriveSpec; 7] {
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

pub fn model(spec: DriveSpec) -> Model {
    Model::new(&spec).unwrap()
}

pub fn origin() -> Isometry2<f64> {
    Isometry2::identity()
}

pub fn iso(x: f64, y: f64, th: f64) -> Isometry2<f64> {
    Isometry2::new(nalgebra::Vector2::new(x, y), th)
}

/// |a − b| modulo 2π, in [0, π].
pub fn ang_err(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(TAU);
    d.min(TAU - d)
}

pub fn pos_err(pose: &Isometry2<f64>, x: f64, y: f64) -> f64 {
    (pose.translation.x - x).hypot(pose.translation.y - y)
}

#[track_caller]
pub fn assert_pose(pose: &Isometry2<f64>, (x, y, th): (f64, f64, f64), tol: f64, what: &str) {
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
pub fn assert_close(a: f64, b: f64, tol: f64, what: &str) {
    assert!(
        (a - b).abs() <= tol,
        "{what}: {a} vs {b} (diff {:e})",
        (a - b).abs()
    );
}

#[track_caller]
pub fn assert_twist(a: Twist, b: Twist, tol: f64, what: &str) {
    assert_close(a.vx, b.vx, tol, &format!("{what} vx"));
    assert_close(a.vy, b.vy, tol, &format!("{what} vy"));
    assert_close(a.omega, b.omega, tol, &format!("{what} omega"));
}

/// The pose after rotating `p0` about its ICC: a rigid motion with body speed `v`
/// forward and turn rate `omega` held for `t` from `p0 = (x0, y0, θ0)`.
/// Lecture 2.2.1: ICC = (x − R sin θ, y + R cos θ), R = v/ω; the new pose is the old one
/// rotated by ωt about the ICC.
pub fn icc_rotation(p0: (f64, f64, f64), v: f64, omega: f64, t: f64) -> (f64, f64, f64) {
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
pub fn body_twist_closed_form(p0: (f64, f64, f64), tw: Twist, t: f64) -> (f64, f64, f64) {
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

pub fn ack_state(m: &Model) -> (f64, f64, [f64; 2]) {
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

pub fn dyn_rates(m: &Model) -> [f64; 2] {
    match m.report() {
        DriveState::DiffDynamics(DiffDynamicsState { wheel_rates, .. }) => wheel_rates,
        other => panic!("not a diff_dynamics report: {other:?}"),
    }
}

pub fn robot(id: &str, drive: DriveSpec, pose: Pose) -> RobotSpec {
    RobotSpec {
        sensors: Vec::new(),
        footprint: None,
        collisions: None,
        id: id.to_owned(),
        drive,
        pose,
        command_timeout: None,
        server: None,
        odometry: None,
    }
}

/// Lecture 2.2.5 (Holland): v₁ = v_x + ωR, v₂ = −v_x/2 + (√3/2)v_y + ωR,
/// v₃ = −v_x/2 − (√3/2)v_y + ωR.
pub fn holland(t: Twist, big_r: f64) -> [f64; 3] {
    let h = 3f64.sqrt() / 2.0;
    [
        t.vx + t.omega * big_r,
        -t.vx / 2.0 + h * t.vy + t.omega * big_r,
        -t.vx / 2.0 - h * t.vy + t.omega * big_r,
    ]
}

/// Taheri et al. 2015 (mecanum.rs doc): FL, FR, RL, RR.
pub fn taheri(t: Twist, l: f64) -> [f64; 4] {
    [
        t.vx - t.vy - l * t.omega,
        t.vx + t.vy + l * t.omega,
        t.vx + t.vy - l * t.omega,
        t.vx - t.vy + l * t.omega,
    ]
}

#[track_caller]
pub fn assert_wheels<const K: usize>(a: [f64; K], b: [f64; K], tol: f64, what: &str) {
    for (i, (x, y)) in a.iter().zip(&b).enumerate() {
        assert_close(*x, *y, tol, &format!("{what} wheel {i}"));
    }
}

pub fn twist_grid() -> Vec<Twist> {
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
