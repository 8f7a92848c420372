//! Three-wheel omnidirectional drive, lecture 2.2.5 (Holland 1983): wheels at 120°, r the
//! effective wheel radius, R the wheels' distance from the pivot axis C, v_i = ω_i·r.
//!
//! Inverse kinematics (lecture 2.2.5): v₁ = v_x + ω_p R,
//! v₂ = −v_x/2 + (√3/2)·v_y + ω_p R, v₃ = −v_x/2 − (√3/2)·v_y + ω_p R.
//! Forward kinematics: v_x = (2v₁ − v₂ − v₃)/3, v_y = (v₂ − v₃)/√3, ω_p = (v₁+v₂+v₃)/(3R)
//! (the lecture's 1.734 is a typo for √3). (v_x, v_y) are in the robot frame; a constant
//! body twist integrates exactly ([`se2::exp`]).

use super::{body, encoded, Body, Encoded, WheelAt};
use std::f64::consts::TAU;
use fleetsim_proto::drive::Omni3State;
use super::{bounded, check_limit, roll, scale_to_limit, wrong_drive, DriveModel, Ik};
use crate::se2;
use fleetsim_proto::limits;
use fleetsim_proto::spec::Omni3Params;
use fleetsim_proto::{Command, DriveKind, DriveSpec, DriveState, ProtoError, Twist};
use nalgebra::Isometry2;

const SQRT3: f64 = 1.732_050_807_568_877_2;

model_newtype!(
    /// The three-wheel omnidirectional drive's equations over its parameters.
    Omni3(Omni3Params)
);

/// Wheel rim speeds v₁, v₂, v₃ (m/s).
pub type Wheels = [f64; 3];

/// Accumulated wheel rotations (rad).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct State {
    pub wheel_angles: [f64; 3],
}

impl Omni3 {
    /// Holland's equations: wheel speeds for a body twist (unclamped).
    pub fn wheel_speeds(&self, t: Twist) -> Wheels {
        let w = t.omega * self.base_radius;
        [
            t.vx + w,
            -t.vx / 2.0 + SQRT3 / 2.0 * t.vy + w,
            -t.vx / 2.0 - SQRT3 / 2.0 * t.vy + w,
        ]
    }

    /// Holland's equations inverted: the body twist of wheel speeds.
    pub fn body_twist(&self, v: &Wheels) -> Twist {
        Twist::new(
            (2.0 * v[0] - v[1] - v[2]) / 3.0,
            (v[1] - v[2]) / SQRT3,
            (v[0] + v[1] + v[2]) / (3.0 * self.base_radius),
        )
    }
}

impl DriveModel for Omni3 {
    type Input = Wheels;
    type State = State;
    const KIND: DriveKind = DriveKind::Omni3;
    const KINEMATIC: bool = true;
    type Prepared = ();

    fn validate(&self) -> Result<(), ProtoError> {
        bounded("wheel_radius", self.wheel_radius, limits::LENGTH)?;
        bounded("base_radius", self.base_radius, limits::LENGTH)?;
        bounded("max_wheel_speed", self.max_wheel_speed, limits::SPEED)
    }

    fn native(&self, _: &State, cmd: &Command) -> Result<Wheels, ProtoError> {
        match *cmd {
            Command::Omni3 { wheels } => {
                check_limit("wheels", &wheels, self.max_wheel_speed)?;
                Ok(wheels)
            }
            _ => Err(wrong_drive(Self::KIND, cmd)),
        }
    }

    fn forward(&self, _: &State, v: &Wheels) -> Twist {
        self.body_twist(v)
    }

    fn inverse(&self, _: &State, t: Twist) -> Ik<Wheels> {
        let v = scale_to_limit(self.wheel_speeds(t), self.max_wheel_speed);
        Ik::new(v, t, self.body_twist(&v))
    }

    #[inline]
    fn step(&self, pose: &mut Isometry2<f64>, s: &mut State, v: &Wheels, dt: f64) {
        se2::compose(pose, &se2::exp(self.body_twist(v), dt));
        roll(&mut s.wheel_angles, v, dt, self.wheel_radius);
    }

    fn roll_steady(&self, s: &mut State, v: &Wheels, t: f64) {
        roll(&mut s.wheel_angles, v, t, self.wheel_radius);
    }

    fn command(&self, _: &State, v: &Wheels) -> Command {
        Command::Omni3 { wheels: *v }
    }

    fn report(&self, s: &State, v: &Wheels) -> DriveState {
        DriveState::Omni3(Omni3State {
            wheel_speeds: *v,
            wheel_angles: s.wheel_angles,
        })
    }

    const HOLONOMIC: bool = true;

    fn encoder_radius(&self) -> f64 {
        self.wheel_radius
    }

    /// Holland's equations (lecture 2.2.5).
    fn encoder_travel(&self, xi: Twist) -> Encoded {
        encoded(self.wheel_speeds(xi))
    }

    /// Holland's equations inverted.
    fn reckon(&self, d: &Encoded, _steer: f64) -> Twist {
        self.body_twist(&[d[0], d[1], d[2]])
    }

    /// Translating on a circle while spinning.
    fn demo(&self, t: f64) -> Command {
        Command::twist(Twist::new(0.3 * (0.5 * t).cos(), 0.3 * (0.5 * t).sin(), 0.4))
    }

    fn body(&self, _drive: &DriveState) -> Body {
        let big = self.base_radius;
        let wheels = (0..3)
            .map(|i| {
                // wheel i at angle 2πi/3, rolling tangentially (Holland's layout)
                let a = TAU * f64::from(i) / 3.0;
                WheelAt::new(
                    big * a.cos(),
                    big * a.sin(),
                    self.wheel_radius.max(0.02),
                    a + TAU / 4.0,
                )
            })
            .collect();
        Body {
            outline: body::circle(1.1 * big),
            wheels,
            length: 1.1 * big,
        }
    }

    fn spec(&self) -> DriveSpec {
        DriveSpec::Omni3(self.0)
    }
}
