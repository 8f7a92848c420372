//! Synchronous drive, lecture 2.2.2: every wheel rolls at one speed v and steers at one
//! rate ω, so the wheels stay parallel and θ is their common direction.
//!
//! Kinematics (lecture 2.2.2, direct kinematics): ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω — the
//! same exact arc as the differential drive for inputs held over a step ([`se2::exp`]).
//! Inverse kinematics (lecture): v and ω are set independently; the two special cases
//! (v = 0: turn in place; ω = 0: straight line) are the rotate–drive–rotate strategy.
//! Odometry: d = 2πN·R_e/C_e (lecture 2.2.2); [`State::wheel_angle`] is 2πN.

use super::{body, encoded, Body, Encoded, SteerSensor, WheelAt};
use std::f64::consts::TAU;
use fleetsim_proto::drive::SynchronousState;
use super::{bounded, check_limit, wrong_drive, DriveModel, Ik};
use crate::se2;
use fleetsim_proto::limits;
use fleetsim_proto::spec::SynchronousParams;
use fleetsim_proto::{Command, DriveKind, DriveSpec, DriveState, ProtoError, Twist};
use nalgebra::Isometry2;

model_newtype!(
    /// The synchronous drive's equations over its parameters.
    Synchronous(SynchronousParams)
);

/// Rolling speed v (m/s) and steering rate ω (rad/s).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Input {
    pub v: f64,
    pub omega: f64,
}

/// Accumulated wheel rotation (rad).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct State {
    pub wheel_angle: f64,
}

impl DriveModel for Synchronous {
    type Input = Input;
    type State = State;
    const KIND: DriveKind = DriveKind::Synchronous;
    const KINEMATIC: bool = true;
    type Prepared = ();

    fn validate(&self) -> Result<(), ProtoError> {
        bounded("wheel_radius", self.wheel_radius, limits::LENGTH)?;
        bounded("max_speed", self.max_speed, limits::SPEED)?;
        bounded("max_steer_rate", self.max_steer_rate, limits::ANGULAR_RATE)
    }

    fn native(&self, _: &State, cmd: &Command) -> Result<Input, ProtoError> {
        match *cmd {
            Command::Synchronous { v, omega } => {
                check_limit("v", &[v], self.max_speed)?;
                check_limit("omega", &[omega], self.max_steer_rate)?;
                Ok(Input { v, omega })
            }
            _ => Err(wrong_drive(Self::KIND, cmd)),
        }
    }

    fn forward(&self, _: &State, i: &Input) -> Twist {
        Twist::new(i.v, 0.0, i.omega)
    }

    /// v = v_x, ω = ω, both scaled by one factor into the limits (keeping the path's
    /// curvature); v_y cannot be produced.
    fn inverse(&self, _: &State, t: Twist) -> Ik<Input> {
        let k = [
            t.vx.abs() / self.max_speed,
            t.omega.abs() / self.max_steer_rate,
        ]
        .into_iter()
        .fold(1.0f64, f64::max);
        let i = Input {
            v: t.vx / k,
            omega: t.omega / k,
        };
        Ik::new(i, t, self.forward(&State::default(), &i))
    }

    #[inline]
    fn step(&self, pose: &mut Isometry2<f64>, s: &mut State, i: &Input, dt: f64) {
        se2::compose(pose, &se2::exp(Twist::new(i.v, 0.0, i.omega), dt));
        s.wheel_angle += i.v * dt / self.wheel_radius;
    }

    fn roll_steady(&self, s: &mut State, i: &Input, t: f64) {
        s.wheel_angle += i.v * t / self.wheel_radius;
    }

    fn command(&self, _: &State, i: &Input) -> Command {
        Command::Synchronous {
            v: i.v,
            omega: i.omega,
        }
    }

    fn report(&self, s: &State, i: &Input) -> DriveState {
        DriveState::Synchronous(SynchronousState {
            speed: i.v,
            steer_rate: i.omega,
            wheel_angle: s.wheel_angle,
        })
    }

    const STEER_SENSOR: SteerSensor = SteerSensor::Incremental;

    fn encoder_radius(&self) -> f64 {
        self.wheel_radius
    }

    /// The one rolling encoder measures the rolling distance v (lecture 2.2.2).
    fn encoder_travel(&self, xi: Twist) -> Encoded {
        encoded([xi.vx])
    }

    /// Lecture 2.2.2: v = d, ω = the steering encoder's rotation (the wheels turn with
    /// the robot).
    fn reckon(&self, d: &Encoded, steer: f64) -> Twist {
        Twist::new(d[0], 0.0, steer)
    }

    /// Rolling with a swinging steering rate.
    fn demo(&self, t: f64) -> Command {
        Command::Synchronous {
            v: 0.4,
            omega: 0.8 * (0.5 * t).sin(),
        }
    }

    fn body(&self, _drive: &DriveState) -> Body {
        let r = (4.0 * self.wheel_radius).max(0.15);
        let wheels = (0..3)
            .map(|i| {
                let a = TAU * f64::from(i) / 3.0;
                WheelAt::new(0.6 * r * a.cos(), 0.6 * r * a.sin(), self.wheel_radius, 0.0)
            })
            .collect();
        Body {
            outline: body::circle(r),
            wheels,
            length: r,
        }
    }

    fn spec(&self) -> DriveSpec {
        DriveSpec::Synchronous(self.0)
    }
}
