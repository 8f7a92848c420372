//! Property tests of the simulation core and the wire codec: JSON round trips, the
//! continuity of the SE(2) exponential at ω = 0, the differential drive's inverse and
//! forward kinematics, and parameter validation for every drive type.

#![allow(clippy::unwrap_used)]

use fleetsim_proto::codec::{decode, decode_specs, encode};
use fleetsim_proto::limits;
use fleetsim_proto::spec::{
    AckermannParams, DiffDynamicsParams, DifferentialParams, MecanumParams, Omni3Params,
    SynchronousParams, TricycleParams,
};
use fleetsim_proto::{Command, DriveSpec, ErrorCode, Pose, RobotSpec, Twist};
use fleetsim_sim::drive::differential::Wheels;
use fleetsim_sim::drive::{
    Ackermann, DiffDynamics, Differential, Mecanum, Omni3, Synchronous, Tricycle,
};
use fleetsim_sim::{se2, DriveModel, Model, World};
use proptest::prelude::*;
use std::f64::consts::FRAC_PI_2;

// ---------------------------------------------------------------------------------------
// Strategies
// ---------------------------------------------------------------------------------------

/// Any finite f64: everyday magnitudes most of the time, the whole range (subnormals,
/// ±0, huge) the rest.
fn finite() -> impl Strategy<Value = f64> {
    use prop::num::f64 as f;
    prop_oneof![
        3 => -1e3..1e3f64,
        1 => f::POSITIVE | f::NEGATIVE | f::NORMAL | f::SUBNORMAL | f::ZERO,
    ]
}

/// Any finite f64 of magnitude at most `limit` (a documented limit of
/// `fleetsim_proto::limits`): subnormals, ±0 and the largest allowed included.
fn up_to(limit: f64) -> impl Strategy<Value = f64> {
    use prop::num::f64 as f;
    prop_oneof![
        3 => -1e3..1e3f64,
        1 => (f::POSITIVE | f::NEGATIVE | f::NORMAL | f::SUBNORMAL | f::ZERO)
            .prop_filter("within the limit", move |x| x.abs() <= limit),
        1 => Just(limit),
    ]
}

fn non_negative() -> impl Strategy<Value = f64> {
    use prop::num::f64 as f;
    prop_oneof![
        Just(0.0),
        0.0..1e6f64,
        f::POSITIVE | f::NORMAL | f::SUBNORMAL,
    ]
}

fn id() -> impl Strategy<Value = String> {
    "[A-Za-z0-9_.-]{1,64}"
}

fn command() -> impl Strategy<Value = Command> {
    let f = finite;
    prop_oneof![
        Just(Command::Stop {}),
        (
            up_to(limits::TWIST),
            up_to(limits::TWIST),
            up_to(limits::TWIST)
        )
            .prop_map(|(vx, vy, omega)| Command::Twist { vx, vy, omega }),
        (f(), f()).prop_map(|(left, right)| Command::Wheels { left, right }),
        (f(), f()).prop_map(|(left, right)| Command::Torques { left, right }),
        (f(), f()).prop_map(|(v, omega)| Command::Synchronous { v, omega }),
        (f(), f()).prop_map(|(v, steer)| Command::Tricycle { v, steer }),
        (f(), f()).prop_map(|(v, steer)| Command::Ackermann { v, steer }),
        (f(), f()).prop_map(|(v, steer_rate)| Command::AckermannRate { v, steer_rate }),
        [f(), f(), f()].prop_map(|wheels| Command::Omni3 { wheels }),
        [f(), f(), f(), f()].prop_map(|wheels| Command::Mecanum { wheels }),
    ]
}

/// Any drive spec with finite numbers (the codec does not check drive limits).
fn any_drive() -> impl Strategy<Value = DriveSpec> {
    let f = finite;
    prop_oneof![
        (f(), f(), f()).prop_map(|(a, b, c)| DriveSpec::Differential(DifferentialParams {
            wheel_separation: a,
            wheel_radius: b,
            max_wheel_speed: c
        })),
        (f(), f(), f(), f(), f(), f(), f(), f()).prop_map(|(a, b, c, d, e, g, h, i)| {
            DriveSpec::DiffDynamics(DiffDynamicsParams {
                wheel_separation: a,
                wheel_radius: b,
                mass: c,
                com_offset: d,
                inertia: e,
                wheel_inertia: g,
                friction: h,
                max_torque: i,
            })
        }),
        (f(), f(), f()).prop_map(|(a, b, c)| DriveSpec::Synchronous(SynchronousParams {
            wheel_radius: a,
            max_speed: b,
            max_steer_rate: c
        })),
        (f(), f(), f(), f()).prop_map(|(a, b, c, d)| DriveSpec::Tricycle(TricycleParams {
            wheelbase: a,
            wheel_radius: b,
            max_speed: c,
            max_steer_angle: d,
            rear_track: None,
        })),
        (f(), f(), f(), f(), f(), f()).prop_map(|(a, b, c, d, e, g)| {
            DriveSpec::Ackermann(AckermannParams {
                wheelbase: a,
                track: b,
                wheel_radius: c,
                max_speed: d,
                max_steer_angle: e,
                max_steer_rate: g,
            })
        }),
        (f(), f(), f()).prop_map(|(a, b, c)| DriveSpec::Omni3(Omni3Params {
            wheel_radius: a,
            base_radius: b,
            max_wheel_speed: c
        })),
        (f(), f(), f(), f()).prop_map(|(a, b, c, d)| DriveSpec::Mecanum(MecanumParams {
            wheel_radius: a,
            half_length: b,
            half_width: c,
            max_wheel_speed: d
        })),
    ]
}

fn robot_spec() -> impl Strategy<Value = RobotSpec> {
    (
        id(),
        any_drive(),
        (
            up_to(limits::COORDINATE),
            up_to(limits::COORDINATE),
            up_to(limits::HEADING),
        ),
        prop::option::of(
            non_negative().prop_filter("a documented timeout", |t| *t <= limits::COMMAND_TIMEOUT),
        ),
        prop::option::of(id()),
    )
        .prop_map(
            |(id, drive, (x, y, theta), command_timeout, server)| RobotSpec {
                sensors: Vec::new(),
                footprint: None,
                collisions: None,
                id,
                drive,
                pose: Pose::new(x, y, theta),
                command_timeout,
                server,
                odometry: None,
            },
        )
}

fn geom() -> impl Strategy<Value = f64> {
    prop_oneof![1e-3..10.0f64, 10.0..1e3f64]
}

/// A drive spec that passes validation.
fn valid_drive() -> impl Strategy<Value = DriveSpec> {
    let g = geom;
    prop_oneof![
        (g(), g(), g()).prop_map(|(a, b, c)| DriveSpec::Differential(DifferentialParams {
            wheel_separation: a,
            wheel_radius: b,
            max_wheel_speed: c
        })),
        (
            0.05..2.0f64,
            0.01..0.5f64,
            0.1..100.0f64,
            -1.0..1.0f64,
            0.01..10.0f64,
            0.0..1.0f64,
            g(),
            g()
        )
            .prop_map(|(a, b, c, d, e, f, h, i)| {
                DriveSpec::DiffDynamics(DiffDynamicsParams {
                    wheel_separation: a,
                    wheel_radius: b,
                    mass: c,
                    com_offset: d,
                    inertia: e,
                    wheel_inertia: f,
                    friction: h,
                    max_torque: i,
                })
            }),
        (g(), g(), g()).prop_map(|(a, b, c)| DriveSpec::Synchronous(SynchronousParams {
            wheel_radius: a,
            max_speed: b,
            max_steer_rate: c
        })),
        (g(), g(), g(), 0.01..=1.0f64).prop_map(|(a, b, c, k)| DriveSpec::Tricycle(
            TricycleParams {
                wheelbase: a,
                wheel_radius: b,
                max_speed: c,
                max_steer_angle: k * FRAC_PI_2,
                rear_track: None,
            }
        )),
        (0.05..5.0f64, 0.05..3.0f64, g(), g(), 0.01..0.99f64, g()).prop_map(
            |(d, tr, c, e, k, h)| {
                DriveSpec::Ackermann(AckermannParams {
                    wheelbase: d,
                    track: tr,
                    wheel_radius: c,
                    max_speed: e,
                    max_steer_angle: k * (2.0 * d / tr).atan(),
                    max_steer_rate: h,
                })
            }
        ),
        (g(), g(), g()).prop_map(|(a, b, c)| DriveSpec::Omni3(Omni3Params {
            wheel_radius: a,
            base_radius: b,
            max_wheel_speed: c
        })),
        (g(), g(), g(), g()).prop_map(|(a, b, c, d)| DriveSpec::Mecanum(MecanumParams {
            wheel_radius: a,
            half_length: b,
            half_width: c,
            max_wheel_speed: d
        })),
    ]
}

// ---------------------------------------------------------------------------------------
// Codec round trips
// ---------------------------------------------------------------------------------------

/// Within a few units in the last place (same sign). Without serde_json's
/// `float_roundtrip` feature its parser was off by up to 2 ulp (measured over 2·10⁶
/// random doubles); the `*_bit_exactly` tests hold the codec to exact round trips.
fn ulp_eq(a: f64, b: f64) -> bool {
    a == b || (a.signum() == b.signum() && a.to_bits().abs_diff(b.to_bits()) <= 4)
}

/// A command's tag and numbers.
fn command_numbers(c: &Command) -> (&'static str, Vec<f64>) {
    let v = match *c {
        Command::Stop {} => vec![],
        Command::Twist { vx, vy, omega } => vec![vx, vy, omega],
        Command::Wheels { left, right } | Command::Torques { left, right } => vec![left, right],
        Command::Synchronous { v, omega } => vec![v, omega],
        Command::Tricycle { v, steer } | Command::Ackermann { v, steer } => vec![v, steer],
        Command::AckermannRate { v, steer_rate } => vec![v, steer_rate],
        Command::Omni3 { wheels } => wheels.to_vec(),
        Command::Mecanum { wheels } => wheels.to_vec(),
    };
    (c.type_name(), v)
}

/// Equal but for a few ulp per number.
fn specs_close(a: &RobotSpec, b: &RobotSpec) -> bool {
    let (mut da, mut db) = (a.drive, b.drive);
    let fa: Vec<f64> = fields(&mut da).into_iter().map(|f| *f.2).collect();
    let fb: Vec<f64> = fields(&mut db).into_iter().map(|f| *f.2).collect();
    a.id == b.id
        && a.server == b.server
        && a.drive.kind() == b.drive.kind()
        && fa.iter().zip(&fb).all(|(x, y)| ulp_eq(*x, *y))
        && ulp_eq(a.pose.x, b.pose.x)
        && ulp_eq(a.pose.y, b.pose.y)
        && ulp_eq(a.pose.theta, b.pose.theta)
        && match (a.command_timeout, b.command_timeout) {
            (None, None) => true,
            (Some(x), Some(y)) => ulp_eq(x, y),
            _ => false,
        }
}

fn decode_or_fail<T: serde::de::DeserializeOwned + fleetsim_proto::codec::Validate>(
    bytes: &[u8],
) -> Result<T, TestCaseError> {
    decode(bytes)
        .map_err(|e| TestCaseError::fail(format!("{e} for {}", String::from_utf8_lossy(bytes))))
}

proptest! {
    /// Every command survives the codec: same variant, same numbers to within a few ulp.
    #[test]
    fn command_json_round_trips(c in command()) {
        let bytes = encode(&c);
        let back: Command = decode_or_fail(&bytes)?;
        let (ta, na) = command_numbers(&c);
        let (tb, nb) = command_numbers(&back);
        prop_assert_eq!(ta, tb);
        prop_assert!(na.iter().zip(&nb).all(|(x, y)| ulp_eq(*x, *y)), "{c:?} came back as {back:?}");
    }

    /// Bit for bit. serde_json without its `float_roundtrip` feature parses some
    /// shortest-representation floats 1 ulp off (e.g. 63.283629503159716 comes back as
    /// 63.28362950315971, 1.466663490761927e-19 as 1.4666634907619272e-19).
    #[test]
    fn command_json_round_trips_bit_exactly(c in command()) {
        let bytes = encode(&c);
        let back: Command = decode_or_fail(&bytes)?;
        prop_assert_eq!(back, c, "{}", String::from_utf8_lossy(&bytes));
        // −0.0 included: re-encoding gives the same bytes.
        prop_assert_eq!(encode(&back), bytes);
    }

    #[test]
    fn robot_spec_json_round_trips(s in robot_spec()) {
        let bytes = encode(&s);
        let back: RobotSpec = decode_or_fail(&bytes)?;
        prop_assert!(specs_close(&back, &s), "{s:?} came back as {back:?}");
        // A spawn payload of one spec …
        let one = decode_specs(&bytes).map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert_eq!(one.len(), 1);
        prop_assert!(specs_close(&one[0], &s));
    }

    #[test]
    fn spec_batches_round_trip(specs in prop::collection::vec(robot_spec(), 0..6)) {
        // … or an array of them.
        let bytes = encode(&specs);
        let back = decode_specs(&bytes).map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert_eq!(back.len(), specs.len());
        prop_assert!(back.iter().zip(&specs).all(|(a, b)| specs_close(a, b)));
    }

    #[test]
    fn robot_spec_json_round_trips_bit_exactly(specs in prop::collection::vec(robot_spec(), 1..4)) {
        let bytes = encode(&specs[0]);
        let back: RobotSpec = decode_or_fail(&bytes)?;
        prop_assert_eq!(&back, &specs[0]);
        prop_assert_eq!(encode(&back), bytes);
        let bytes = encode(&specs);
        prop_assert_eq!(decode_specs(&bytes).map_err(|e| TestCaseError::fail(e.to_string()))?, specs);
    }
}

/// The two values proptest found, pinned (a plain test, so it runs without proptest).
#[test]

fn codec_float_regressions() {
    for x in [
        63.283629503159716f64,
        1.466663490761927e-19,
        -1.1923196734836511e-303,
    ] {
        let c = Command::Twist {
            vx: x,
            vy: 0.0,
            omega: 0.0,
        };
        let back: Command = decode(&encode(&c)).unwrap();
        assert_eq!(
            back,
            c,
            "{x:e} ({:#x}) does not survive the codec",
            x.to_bits()
        );
    }
}

// ---------------------------------------------------------------------------------------
// se2::exp
// ---------------------------------------------------------------------------------------

fn small_rate_phi() -> impl Strategy<Value = f64> {
    // φ = ω·dt around the series threshold (1e-4) and well below it, both signs.
    prop_oneof![
        -1e-2..1e-2f64,
        -3e-4..3e-4f64,
        (0.5e-4..2e-4f64, any::<bool>()).prop_map(|(p, neg)| if neg { -p } else { p }),
        -1e-9..1e-9f64,
    ]
}

proptest! {
    /// |exp(ω) − exp(0)| ≤ C·|ω| with C = |v|·dt² + dt (the exact derivative bound is
    /// |v| dt²/2 for the translation and dt for the angle).
    #[test]
    fn exp_is_continuous_as_the_rate_vanishes(
        vx in -5.0..5.0f64,
        vy in -5.0..5.0f64,
        dt in 1e-3..2.0f64,
        phi in small_rate_phi(),
    ) {
        let w = phi / dt;
        let a = se2::exp(Twist::new(vx, vy, w), dt);
        let z = se2::exp(Twist::new(vx, vy, 0.0), dt);
        let v = vx.hypot(vy);
        let c = v * dt * dt + dt;
        let eps = 8.0 * f64::EPSILON * (v * dt).max(f64::MIN_POSITIVE);
        let dtrans = (a.translation.vector - z.translation.vector).norm();
        let drot = (a.rotation.angle() - z.rotation.angle()).abs();
        prop_assert!(dtrans <= c * w.abs() + eps, "translation jumps by {dtrans:e} at ω = {w:e}");
        prop_assert!(drot <= c * w.abs() + eps, "rotation jumps by {drot:e} at ω = {w:e}");
        // The straight line itself: (v_x dt, v_y dt), no rotation.
        prop_assert!((z.translation.x - vx * dt).abs() <= eps);
        prop_assert!((z.translation.y - vy * dt).abs() <= eps);
        prop_assert_eq!(z.rotation.angle(), 0.0);
    }

    /// Lipschitz across the series threshold: two nearby rates give nearby motions.
    #[test]
    fn exp_is_lipschitz_across_the_series_threshold(
        vx in -5.0..5.0f64,
        vy in -5.0..5.0f64,
        dt in 1e-3..2.0f64,
        p1 in small_rate_phi(),
        p2 in small_rate_phi(),
    ) {
        let (w1, w2) = (p1 / dt, p2 / dt);
        let a = se2::exp(Twist::new(vx, vy, w1), dt);
        let b = se2::exp(Twist::new(vx, vy, w2), dt);
        let v = vx.hypot(vy);
        let c = v * dt * dt + dt;
        let eps = 8.0 * f64::EPSILON * (v * dt).max(f64::MIN_POSITIVE);
        let dtrans = (a.translation.vector - b.translation.vector).norm();
        prop_assert!(dtrans <= c * (w1 - w2).abs() + eps, "{dtrans:e} for ω {w1:e} vs {w2:e}");
    }

    /// Away from 0 the exponential is the ICC rotation written out.
    #[test]
    fn exp_matches_the_closed_form(
        vx in -5.0..5.0f64,
        vy in -5.0..5.0f64,
        dt in 1e-2..2.0f64,
        phi in prop_oneof![1e-3..3.0f64, -3.0..-1e-3f64],
    ) {
        let w = phi / dt;
        let e = se2::exp(Twist::new(vx, vy, w), dt);
        let x = (vx * phi.sin() + vy * (phi.cos() - 1.0)) / w;
        let y = (vx * (1.0 - phi.cos()) + vy * phi.sin()) / w;
        let tol = 1e-12 * (vx.abs() + vy.abs()).max(1.0) * dt;
        prop_assert!((e.translation.x - x).abs() <= tol);
        prop_assert!((e.translation.y - y).abs() <= tol);
        prop_assert!((e.rotation.angle() - phi).abs() <= 1e-15);
    }
}

// ---------------------------------------------------------------------------------------
// Differential drive IK ∘ FK
// ---------------------------------------------------------------------------------------

proptest! {
    /// For wheel speeds within the limits, the lecture's twist v = (v_R+v_L)/2,
    /// ω = (v_R−v_L)/D goes through IK to the same wheels and back through FK to itself.
    #[test]
    fn differential_ik_fk_identity_within_limits(
        sep in 0.05..2.0f64,
        radius in 0.01..0.5f64,
        max in 0.1..5.0f64,
        fl in -1.0..=1.0f64,
        fr in -1.0..=1.0f64,
    ) {
        let p = Differential(DifferentialParams { wheel_separation: sep, wheel_radius: radius, max_wheel_speed: max });
        let (vl, vr) = (fl * max, fr * max);
        let want = Twist::new((vr + vl) / 2.0, 0.0, (vr - vl) / sep);
        let ik = p.inverse(&Default::default(), want);
        prop_assert!(!ik.saturated, "{want:?} saturated");
        prop_assert!((ik.input.left - vl).abs() <= 1e-12 * max);
        prop_assert!((ik.input.right - vr).abs() <= 1e-12 * max);
        let back = p.forward(&Default::default(), &ik.input);
        prop_assert!((back.vx - want.vx).abs() <= 1e-12 * max);
        prop_assert_eq!(back.vy, 0.0);
        prop_assert!((back.omega - want.omega).abs() <= 1e-12 * max / sep);
        // FK of the wheels directly, too.
        let fk = p.body_twist(&Wheels { left: vl, right: vr });
        prop_assert!((fk.vx - want.vx).abs() <= 1e-15 * max);
        prop_assert!((fk.omega - want.omega).abs() <= 1e-15 * max / sep);
        // And through the model.
        let mut m = Model::new(&DriveSpec::Differential(p.0)).unwrap();
        prop_assert_eq!(m.command(&Command::twist(want)), Ok(false));
    }

    /// Any twist: IK scales (v, ω) by one factor k ≤ 1 into the limits, drops v_y, and
    /// reports `saturated` exactly when the result differs from the request.
    #[test]
    fn differential_ik_scales_into_limits(
        sep in 0.05..2.0f64,
        max in 0.1..5.0f64,
        vx in -20.0..20.0f64,
        vy in prop_oneof![Just(0.0), -1.0..1.0f64],
        w in -50.0..50.0f64,
    ) {
        let p = Differential(DifferentialParams { wheel_separation: sep, wheel_radius: 0.05, max_wheel_speed: max });
        let want = Twist::new(vx, vy, w);
        let ik = p.inverse(&Default::default(), want);
        let (vl, vr) = (vx - w * sep / 2.0, vx + w * sep / 2.0);
        let top = vl.abs().max(vr.abs());
        let k = if top > max { max / top } else { 1.0 };
        prop_assert!(ik.input.left.abs() <= max * (1.0 + 1e-15));
        prop_assert!(ik.input.right.abs() <= max * (1.0 + 1e-15));
        prop_assert!((ik.input.left - k * vl).abs() <= 1e-12 * max);
        prop_assert!((ik.input.right - k * vr).abs() <= 1e-12 * max);
        prop_assert_eq!(ik.achieved.vy, 0.0);
        let differs = (ik.achieved.vx - vx).abs().max(vy.abs()).max((ik.achieved.omega - w).abs()) > 1e-9;
        prop_assert_eq!(ik.saturated, differs);
    }
}

// ---------------------------------------------------------------------------------------
// Validation
// ---------------------------------------------------------------------------------------

#[derive(Debug, Clone, Copy, PartialEq)]
enum Rule {
    /// finite and > 0
    Positive,
    /// finite and ≥ 0
    NonNegative,
    /// finite
    Finite,
}

/// Every numeric field of a drive spec with the rule its model must enforce.
fn fields(spec: &mut DriveSpec) -> Vec<(&'static str, Rule, &mut f64)> {
    use Rule::*;
    match spec {
        DriveSpec::Differential(p) => vec![
            ("wheel_separation", Positive, &mut p.wheel_separation),
            ("wheel_radius", Positive, &mut p.wheel_radius),
            ("max_wheel_speed", Positive, &mut p.max_wheel_speed),
        ],
        DriveSpec::DiffDynamics(p) => vec![
            ("wheel_separation", Positive, &mut p.wheel_separation),
            ("wheel_radius", Positive, &mut p.wheel_radius),
            ("mass", Positive, &mut p.mass),
            ("com_offset", Finite, &mut p.com_offset),
            ("inertia", NonNegative, &mut p.inertia),
            ("wheel_inertia", NonNegative, &mut p.wheel_inertia),
            ("friction", Positive, &mut p.friction),
            ("max_torque", Positive, &mut p.max_torque),
        ],
        DriveSpec::Synchronous(p) => vec![
            ("wheel_radius", Positive, &mut p.wheel_radius),
            ("max_speed", Positive, &mut p.max_speed),
            ("max_steer_rate", Positive, &mut p.max_steer_rate),
        ],
        DriveSpec::Tricycle(p) => vec![
            ("wheelbase", Positive, &mut p.wheelbase),
            ("wheel_radius", Positive, &mut p.wheel_radius),
            ("max_speed", Positive, &mut p.max_speed),
            ("max_steer_angle", Positive, &mut p.max_steer_angle),
        ],
        DriveSpec::Ackermann(p) => vec![
            ("wheelbase", Positive, &mut p.wheelbase),
            ("track", Positive, &mut p.track),
            ("wheel_radius", Positive, &mut p.wheel_radius),
            ("max_speed", Positive, &mut p.max_speed),
            ("max_steer_angle", Positive, &mut p.max_steer_angle),
            ("max_steer_rate", Positive, &mut p.max_steer_rate),
        ],
        DriveSpec::Omni3(p) => vec![
            ("wheel_radius", Positive, &mut p.wheel_radius),
            ("base_radius", Positive, &mut p.base_radius),
            ("max_wheel_speed", Positive, &mut p.max_wheel_speed),
        ],
        DriveSpec::Mecanum(p) => vec![
            ("wheel_radius", Positive, &mut p.wheel_radius),
            ("half_length", Positive, &mut p.half_length),
            ("half_width", Positive, &mut p.half_width),
            ("max_wheel_speed", Positive, &mut p.max_wheel_speed),
        ],
    }
}

/// `DriveModel::validate` of the spec's model, called directly on the newtype.
fn validate(spec: &DriveSpec) -> Result<(), fleetsim_proto::ProtoError> {
    match *spec {
        DriveSpec::Differential(p) => Differential(p).validate(),
        DriveSpec::DiffDynamics(p) => DiffDynamics(p).validate(),
        DriveSpec::Synchronous(p) => Synchronous(p).validate(),
        DriveSpec::Tricycle(p) => Tricycle(p).validate(),
        DriveSpec::Ackermann(p) => Ackermann(p).validate(),
        DriveSpec::Omni3(p) => Omni3(p).validate(),
        DriveSpec::Mecanum(p) => Mecanum(p).validate(),
    }
}

fn bad_value() -> impl Strategy<Value = f64> {
    use prop::num::f64 as f;
    prop_oneof![
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(0.0),
        Just(-0.0),
        -1e3..0.0f64,
        f::NEGATIVE | f::NORMAL | f::SUBNORMAL,
    ]
}

fn spawn_one(drive: DriveSpec) -> (Result<(), ErrorCode>, usize) {
    let mut w = World::new();
    let spec = RobotSpec {
        sensors: Vec::new(),
        footprint: None,
        collisions: None,
        id: "r".into(),
        drive,
        pose: Pose::default(),
        command_timeout: None,
        server: None,
        odometry: None,
    };
    let res = w
        .spawn(vec![spec], 0.0, 0.0)
        .map(|_| ())
        .map_err(|e| e.code);
    (res, w.len())
}

proptest! {
    #[test]
    fn valid_specs_are_accepted(spec in valid_drive()) {
        prop_assert_eq!(validate(&spec), Ok(()));
        let m = Model::new(&spec).map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert_eq!(m.spec(), spec);
        prop_assert_eq!(m.kind(), spec.kind());
        prop_assert_eq!(spawn_one(spec), (Ok(()), 1));
    }

    /// Setting any one field to a non-finite value is `non_finite`; a non-positive value
    /// in a field that must be positive (or a negative one where ≥ 0 is required) is
    /// `out_of_range`. The message names the field, and nothing is spawned.
    #[test]
    fn validation_rejects_bad_numbers(
        spec in valid_drive(),
        pick in any::<prop::sample::Index>(),
        bad in bad_value(),
    ) {
        let mut spec = spec;
        let (name, rule) = {
            let mut fs = fields(&mut spec);
            let i = pick.index(fs.len());
            let (name, rule, f) = &mut fs[i];
            **f = bad;
            (*name, *rule)
        };
        let expected = if !bad.is_finite() {
            Some(ErrorCode::NonFinite)
        } else {
            match rule {
                Rule::Positive => Some(ErrorCode::OutOfRange),
                Rule::NonNegative if bad < 0.0 => Some(ErrorCode::OutOfRange),
                // 0 is allowed here; so is any finite com_offset.
                _ => None,
            }
        };
        prop_assume!(expected.is_some());
        let code = expected.unwrap();
        let err = validate(&spec).expect_err("must be rejected");
        prop_assert_eq!(err.code, code, "{} = {} in {:?}: {}", name, bad, spec, err.message);
        prop_assert!(err.message.contains(name), "message {:?} does not name {name}", err.message);
        prop_assert_eq!(Model::new(&spec).map_err(|e| e.code), Err(code));
        prop_assert_eq!(spawn_one(spec), (Err(code), 0));
    }
}

#[test]
fn every_drive_field_is_covered() {
    // The table above must list every numeric field: count the JSON members.
    let specs = [
        DriveSpec::Differential(DifferentialParams {
            wheel_separation: 1.0,
            wheel_radius: 1.0,
            max_wheel_speed: 1.0,
        }),
        DriveSpec::DiffDynamics(DiffDynamicsParams {
            wheel_separation: 1.0,
            wheel_radius: 1.0,
            mass: 1.0,
            com_offset: 0.0,
            inertia: 1.0,
            wheel_inertia: 1.0,
            friction: 1.0,
            max_torque: 1.0,
        }),
        DriveSpec::Synchronous(SynchronousParams {
            wheel_radius: 1.0,
            max_speed: 1.0,
            max_steer_rate: 1.0,
        }),
        DriveSpec::Tricycle(TricycleParams {
            wheelbase: 1.0,
            wheel_radius: 1.0,
            max_speed: 1.0,
            max_steer_angle: 1.0,
            rear_track: None,
        }),
        DriveSpec::Ackermann(AckermannParams {
            wheelbase: 1.0,
            track: 1.0,
            wheel_radius: 1.0,
            max_speed: 1.0,
            max_steer_angle: 0.5,
            max_steer_rate: 1.0,
        }),
        DriveSpec::Omni3(Omni3Params {
            wheel_radius: 1.0,
            base_radius: 1.0,
            max_wheel_speed: 1.0,
        }),
        DriveSpec::Mecanum(MecanumParams {
            wheel_radius: 1.0,
            half_length: 1.0,
            half_width: 1.0,
            max_wheel_speed: 1.0,
        }),
    ];
    for mut s in specs {
        let json: serde_json::Value = serde_json::from_slice(&encode(&s)).unwrap();
        let members = json.as_object().unwrap().len() - 1; // minus "type"
        assert_eq!(fields(&mut s).len(), members, "{s:?}");
        assert_eq!(validate(&s), Ok(()));
    }
}

#[test]
fn validation_of_the_consistency_rules() {
    let code = |s: DriveSpec| validate(&s).map_err(|e| e.code);
    let tri = TricycleParams {
        wheelbase: 0.5,
        wheel_radius: 0.1,
        max_speed: 1.0,
        max_steer_angle: FRAC_PI_2,
        rear_track: None,
    };
    assert_eq!(code(DriveSpec::Tricycle(tri)), Ok(()));
    assert_eq!(
        code(DriveSpec::Tricycle(TricycleParams {
            max_steer_angle: FRAC_PI_2 + 1e-9,
            ..tri
        })),
        Err(ErrorCode::OutOfRange)
    );
    // Ackermann: the inner wheel must stay below 90°: tan α_max < 2d/D.
    let ack = AckermannParams {
        wheelbase: 0.5,
        track: 0.4,
        wheel_radius: 0.1,
        max_speed: 1.0,
        max_steer_angle: 0.6,
        max_steer_rate: 1.0,
    };
    let lim = (2.0 * 0.5f64 / 0.4).atan();
    assert_eq!(
        code(DriveSpec::Ackermann(AckermannParams {
            max_steer_angle: lim - 1e-6,
            ..ack
        })),
        Ok(())
    );
    assert_eq!(
        code(DriveSpec::Ackermann(AckermannParams {
            max_steer_angle: lim + 1e-6,
            ..ack
        })),
        Err(ErrorCode::OutOfRange)
    );
    assert_eq!(
        code(DriveSpec::Ackermann(AckermannParams {
            max_steer_angle: FRAC_PI_2,
            track: 0.01,
            ..ack
        })),
        Err(ErrorCode::OutOfRange)
    );
    // Dynamics: A − B = 2r²I₁/D² + I₀ must be positive.
    let dy = DiffDynamicsParams {
        wheel_separation: 0.5,
        wheel_radius: 0.1,
        mass: 10.0,
        com_offset: 0.0,
        inertia: 0.0,
        wheel_inertia: 0.0,
        friction: 0.2,
        max_torque: 2.0,
    };
    assert_eq!(
        code(DriveSpec::DiffDynamics(dy)),
        Err(ErrorCode::OutOfRange)
    );
    assert_eq!(
        code(DriveSpec::DiffDynamics(DiffDynamicsParams {
            com_offset: 0.1,
            ..dy
        })),
        Ok(())
    );
    assert_eq!(
        code(DriveSpec::DiffDynamics(DiffDynamicsParams {
            wheel_inertia: 1e-3,
            ..dy
        })),
        Ok(())
    );
}
