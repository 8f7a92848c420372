//! Across drives and the world: omnidirectional inverse/forward kinematics and exact
//! integration, inverse-kinematics clamping and rejected commands for every drive, and
//! the world's spawn, despawn, reset and bit-identical stepping.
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
fn checking_a_command_answers_as_applying_it_would_and_changes_nothing() {
    // Every native command on every drive, and a twist beyond the bounds: `check_command`
    // gives the result `command` then gives, and the world is as it was after the check.
    let mut specs = Vec::new();
    for (k, spec) in all_specs().into_iter().enumerate() {
        specs.push(RobotSpec {
            id: format!("r{k}"),
            drive: spec,
            pose: Pose::default(),
            command_timeout: None,
            server: None,
            sensors: Vec::new(),
            footprint: None,
            collisions: None,
            odometry: None,
        });
    }
    let mut w = World::new();
    w.spawn(specs.clone(), 0.0, 0.0).unwrap();
    let mut cmds = native_commands();
    cmds.push(Command::twist(Twist::new(2e6, 0.0, 0.0)));
    cmds.push(Command::twist(Twist::new(0.3, 0.0, 0.2)));
    for s in &specs {
        for cmd in &cmds {
            let before = w.states();
            let checked = w.check_command(&s.id, cmd);
            assert_eq!(w.states(), before, "checking {cmd:?} changed the world");
            let applied = w.command(&s.id, cmd, 0.0);
            assert_eq!(checked, applied, "{cmd:?} on {}", s.id);
        }
    }
    assert_eq!(
        w.check_command("ghost", &Command::Stop {})
            .unwrap_err()
            .code,
        ErrorCode::UnknownRobot
    );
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
    // Five of each: a kinematic drive's newly commanded robots step four side by side.
    for copy in 0..5 {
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

/// `copies` × the mixed fleet of [`fleet`], ids suffixed by copy.
fn big_fleet(copies: usize) -> Vec<(RobotSpec, Command, Command)> {
    let base = fleet();
    (0..copies)
        .flat_map(|c| {
            base.iter().map(move |(spec, a, b)| {
                let mut spec = spec.clone();
                spec.id = format!("{}-{c}", spec.id);
                spec.pose.x += 40.0 * c as f64;
                (spec, *a, *b)
            })
        })
        .collect()
}

#[test]
fn a_batch_of_commands_is_the_commands_one_by_one_all_or_none() {
    use fleetsim_proto::DriveKind;
    use fleetsim_sim::Handle;
    // 21 robots (one batch worked out store by store) and 21 × 1,600 (past 32,768
    // commands: the stores in parallel): the same states, bit for bit (their JSON), as
    // the same commands one at a time.
    for copies in [1usize, 1600] {
        let f = big_fleet(copies);
        let specs: Vec<RobotSpec> = f.iter().map(|(s, _, _)| s.clone()).collect();
        let (mut one, mut batch) = (World::new(), World::new());
        one.spawn(specs.clone(), 0.0, 0.0).unwrap();
        batch.spawn(specs, 0.0, 0.0).unwrap();
        let handles: Vec<Handle> = f
            .iter()
            .map(|(s, _, _)| batch.handle(&s.id).unwrap())
            .collect();
        for round in 0..3 {
            let cmds: Vec<Command> = f
                .iter()
                .map(|(_, a, b)| if round % 2 == 0 { *a } else { *b })
                .collect();
            let batched: Vec<(Handle, &Command)> = handles.iter().copied().zip(&cmds).collect();
            for ((s, _, _), c) in f.iter().zip(&cmds) {
                one.command(&s.id, c, 0.5 * round as f64).unwrap();
            }
            let n = batch
                .command_handles(&batched, |_| "", 0.5 * round as f64)
                .unwrap();
            assert_eq!(n, f.len());
            for _ in 0..7 {
                one.step(0.01);
                batch.step(0.01);
            }
            assert!(
                serde_json::to_string(&one.states()).unwrap()
                    == serde_json::to_string(&batch.states()).unwrap(),
                "the batched world differs after round {round} of {copies} copies"
            );
        }
        // A bad command (wrong drive) among good ones: nothing applied, and the first
        // refusal in the batch's order is the one reported, whether a command or a
        // robot that is gone.
        let before = batch.states();
        let wrong = Command::Wheels {
            left: 0.1,
            right: 0.1,
        };
        let stop = Command::Stop {};
        let ack = f
            .iter()
            .position(|(s, _, _)| s.drive.kind() == DriveKind::Ackermann)
            .unwrap();
        let mut cmds: Vec<(Handle, &Command)> = handles.iter().map(|h| (*h, &stop)).collect();
        cmds[ack] = (handles[ack], &wrong);
        let e = batch.command_handles(&cmds, |_| "", 9.0).unwrap_err();
        assert_eq!(e.code, ErrorCode::WrongDrive, "{e:?}");
        assert!(
            e.message.starts_with(&format!("commands.{}:", f[ack].0.id)),
            "{e:?}"
        );
        let gone = batch.handle(&f[ack + 1].0.id).unwrap();
        let victim = batch.despawn(&f[ack + 1].0.id).unwrap();
        cmds[ack + 1] = (gone, &stop);
        let e = batch.command_handles(
            &cmds,
            |k| if k == ack + 1 { "the-gone-one" } else { "?" },
            9.0,
        );
        assert_eq!(
            e.unwrap_err().code,
            ErrorCode::WrongDrive,
            "the earlier refusal wins"
        );
        cmds[ack] = (handles[ack], &stop);
        let e = batch
            .command_handles(
                &cmds,
                |k| if k == ack + 1 { "the-gone-one" } else { "?" },
                9.0,
            )
            .unwrap_err();
        assert_eq!(e.code, ErrorCode::UnknownRobot, "{e:?}");
        assert!(e.message.contains("the-gone-one"), "{e:?}");
        // Untouched by the refused batches: every robot as it was (the despawned one
        // left out of the comparison).
        let gone_id = &f[ack + 1].0.id;
        let keep = |v: Vec<fleetsim_proto::RobotState>| -> String {
            // By id: a despawn moves another robot into the freed place.
            let mut v: Vec<_> = v.into_iter().filter(|s| &s.id != gone_id).collect();
            v.sort_by(|a, b| a.id.cmp(&b.id));
            serde_json::to_string(&v).unwrap()
        };
        assert!(
            keep(batch.states()) == keep(before),
            "a refused batch changed a robot"
        );
        drop(victim);
    }
}

#[test]
fn robots_commanded_every_step_then_held_follow_their_models() {
    // A robot given new inputs before every step writes no cached displacement and rolls
    // its wheels from its roll mark; held, it caches the displacement at its second steady
    // step. Against each drive's own model stepped beside it: poses bit for bit, twists
    // exactly, wheel angles and the rest of the drive state within rounding (1e-9).
    let fleet = fleet();
    let mut world = World::new();
    world
        .spawn(fleet.iter().map(|f| f.0.clone()).collect(), 0.0, 0.0)
        .unwrap();
    let mut models: Vec<(Model, Isometry2<f64>)> = fleet
        .iter()
        .map(|(s, _, _)| (model(s.drive), s.pose.to_isometry()))
        .collect();
    // Every step for 40 steps, held for 40, every third step for 40, held again.
    let commanded = |k: usize| k < 40 || (80..120).contains(&k) && k % 3 == 0;
    for k in 0..160 {
        if commanded(k) {
            for ((spec, a, b), (m, _)) in fleet.iter().zip(&mut models) {
                let cmd = if k % 2 == 0 { a } else { b };
                world.command(&spec.id, cmd, 0.0).unwrap();
                m.command(cmd).unwrap();
            }
        }
        world.step(DT);
        for ((spec, _, _), (m, pose)) in fleet.iter().zip(&mut models) {
            m.step(pose, DT);
            let s = world.state(&spec.id).unwrap();
            let want = Pose::from_isometry(pose);
            assert_eq!(
                [s.pose.x, s.pose.y, s.pose.theta].map(f64::to_bits),
                [want.x, want.y, want.theta].map(f64::to_bits),
                "{} at step {k}",
                spec.id
            );
            assert_eq!(s.twist, m.twist(), "{} at step {k}", spec.id);
            let (d, e) = (
                serde_json::to_value(s.drive).unwrap(),
                serde_json::to_value(m.report()).unwrap(),
            );
            assert_close_json(&d, &e, &format!("{} at step {k}", spec.id));
        }
    }
}

/// Sim time is the step count times dt (restarted where dt changes), not a running sum:
/// a million steps of 0.01 s come to 10⁴ s, not 10⁴ s + 1.7e-7; grouped or single steps
/// alike.
#[test]
fn sim_time_is_steps_times_dt_without_drift() {
    let mut w = World::new();
    let d = robot("d", DriveSpec::Differential(diff_p()), Pose::default());
    w.spawn(vec![d], 0.0, 0.0).unwrap();
    w.step_many(0.01, 1_000_000);
    assert_eq!(w.time(), 1_000_000.0 * 0.01);
    assert_eq!(w.time(), 10_000.0);
    let mut single = World::new();
    for _ in 0..1334 {
        single.step(0.01);
    }
    assert_eq!(single.time(), 1334.0 * 0.01);
    // Another dt from here on: counted from where it changed.
    single.step_many(0.02, 100);
    assert_eq!(single.time(), 1334.0 * 0.01 + 100.0 * 0.02);
}
