//! Tricycle drive, lecture 2.2.3: one steered, driven front wheel (speed v_p, angle α) and
//! two passive rear wheels; the reference point is the rear axle midpoint.
//!
//! Forward kinematics (lecture 2.2.3): v = v_p cos α, ω = (v_p/d) sin α
//! (= v_p/√(d² + R²)), R = d·tan(π/2 − α). With α held over a step the motion is an
//! exact arc ([`se2::exp`]); α = ±90° turns the robot in place (θ̇ = ±v_p/d).
//! A steering limit |α| ≤ α_max bounds the turning radius from below.

use super::{Body, Differential, Encoded, SteerSensor, WheelAt};
use fleetsim_proto::drive::TricycleState;
use super::{bounded, wrong_drive, DriveModel, Ik};
use crate::se2;
use fleetsim_proto::error::{positive, within};
use fleetsim_proto::limits;
use fleetsim_proto::spec::TricycleParams;
use fleetsim_proto::{Command, DriveKind, DriveSpec, DriveState, ErrorCode, ProtoError, Twist};
use nalgebra::Isometry2;
use std::f64::consts::FRAC_PI_2;

model_newtype!(
    /// The tricycle drive's equations over its parameters.
    Tricycle(TricycleParams)
);

/// Front wheel speed v_p (m/s) and steering angle α (rad), with sin α and cos α (worked
/// out once, when the inputs are set, rather than at every step).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Input {
    pub v: f64,
    pub steer: f64,
    sin_cos: (f64, f64),
}

impl Input {
    pub fn new(v: f64, steer: f64) -> Self {
        Input {
            v,
            steer,
            sin_cos: crate::se2::sin_cos(steer),
        }
    }
}

impl Default for Input {
    fn default() -> Self {
        Input::new(0.0, 0.0)
    }
}

/// Accumulated front wheel rotation (rad).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct State {
    pub wheel_angle: f64,
}

/// Steered drives (tricycle 2.2.3, Ackermann 2.2.4) share this inverse: the front wheel
/// speed v_p and angle α with v_p cos α = v_x and (v_p/d) sin α = ω, |α| ≤ π/2, then α
/// clamped to ±`max_steer` keeping v_x (so ω drops to what the limit allows) and v_p
/// scaled into ±`max_speed`. `hold` is the angle kept when no motion is asked for.
pub fn steered_inverse(
    wheelbase: f64,
    max_steer: f64,
    max_speed: f64,
    hold: f64,
    t: Twist,
) -> (f64, f64) {
    let lateral = t.omega * wheelbase;
    if t.vx == 0.0 && lateral == 0.0 {
        return (0.0, hold);
    }
    let sign = if t.vx < 0.0 { -1.0 } else { 1.0 };
    let mut steer = (sign * lateral).atan2(sign * t.vx);
    let mut v = sign * t.vx.hypot(lateral);
    if steer.abs() > max_steer {
        steer = steer.clamp(-max_steer, max_steer);
        let c = steer.cos();
        v = if c > 1e-12 { t.vx / c } else { 0.0 };
    }
    (v.clamp(-max_speed, max_speed), steer)
}

/// v = v_p cos α, ω = (v_p/d) sin α (lecture 2.2.3 and 2.2.4).
pub fn steered_twist(wheelbase: f64, v: f64, steer: f64) -> Twist {
    twist_of(wheelbase, v, crate::se2::sin_cos(steer))
}

/// [`steered_twist`] from (sin α, cos α).
#[inline]
fn twist_of(wheelbase: f64, v: f64, (s, c): (f64, f64)) -> Twist {
    Twist::new(v * c, 0.0, v * s / wheelbase)
}

impl Tricycle {
    /// Lecture 2.2.3: R = d·tan(π/2 − α), signed, from the rear axle midpoint to the ICC.
    pub fn turning_radius(&self, steer: f64) -> f64 {
        self.wheelbase * (FRAC_PI_2 - steer).tan()
    }
}

impl Tricycle {
    /// The passive rear axle (track `rear_track`, or `wheelbase` when absent).
    fn rear_axle(&self) -> Differential {
        Differential::axle(self.rear_track.unwrap_or(self.wheelbase), self.wheel_radius)
    }
}

impl DriveModel for Tricycle {
    type Input = Input;
    type State = State;
    const KIND: DriveKind = DriveKind::Tricycle;
    const KINEMATIC: bool = true;
    type Prepared = ();

    fn validate(&self) -> Result<(), ProtoError> {
        bounded("wheelbase", self.wheelbase, limits::LENGTH)?;
        bounded("wheel_radius", self.wheel_radius, limits::LENGTH)?;
        bounded("max_speed", self.max_speed, limits::SPEED)?;
        positive("max_steer_angle", self.max_steer_angle)?;
        if let Some(t) = self.rear_track {
            bounded("rear_track", t, limits::LENGTH)?;
        }
        if self.max_steer_angle > FRAC_PI_2 {
            return Err(ProtoError::new(
                ErrorCode::OutOfRange,
                format!(
                    "`max_steer_angle` must be ≤ π/2, got {}",
                    self.max_steer_angle
                ),
            ));
        }
        Ok(())
    }

    fn native(&self, _: &State, cmd: &Command) -> Result<Input, ProtoError> {
        match *cmd {
            Command::Tricycle { v, steer } => {
                within("v", v, self.max_speed)?;
                within("steer", steer, self.max_steer_angle)?;
                Ok(Input::new(v, steer))
            }
            _ => Err(wrong_drive(Self::KIND, cmd)),
        }
    }

    fn stop(&self, _: &State, i: &Input) -> Input {
        Input { v: 0.0, ..*i }
    }

    fn forward(&self, _: &State, i: &Input) -> Twist {
        twist_of(self.wheelbase, i.v, i.sin_cos)
    }

    fn inverse(&self, _: &State, t: Twist) -> Ik<Input> {
        let (v, steer) =
            steered_inverse(self.wheelbase, self.max_steer_angle, self.max_speed, 0.0, t);
        let i = Input::new(v, steer);
        Ik::new(i, t, self.forward(&State::default(), &i))
    }

    #[inline]
    fn step(&self, pose: &mut Isometry2<f64>, s: &mut State, i: &Input, dt: f64) {
        se2::compose(
            pose,
            &se2::exp(twist_of(self.wheelbase, i.v, i.sin_cos), dt),
        );
        s.wheel_angle += i.v * dt / self.wheel_radius;
    }

    /// Every number of the state and inputs, without the trigonometry of `forward`.
    fn finite(&self, s: &State, i: &Input) -> bool {
        (s.wheel_angle + i.v + i.steer).is_finite()
    }

    fn roll_steady(&self, s: &mut State, i: &Input, t: f64) {
        s.wheel_angle += i.v * t / self.wheel_radius;
    }

    fn command(&self, _: &State, i: &Input) -> Command {
        Command::Tricycle {
            v: i.v,
            steer: i.steer,
        }
    }

    /// The smallest |R| the steering limit allows (0 when α may reach ±90°).
    fn min_turning_radius(&self) -> f64 {
        self.turning_radius(self.max_steer_angle).abs()
    }

    fn report(&self, s: &State, i: &Input) -> DriveState {
        DriveState::Tricycle(TricycleState {
            speed: i.v,
            steer: i.steer,
            wheel_angle: s.wheel_angle,
        })
    }

    const STEER_SENSOR: SteerSensor = SteerSensor::Absolute;

    /// The passive rear wheels carry the encoders (lecture 2.2.3).
    fn encoder_radius(&self) -> f64 {
        self.wheel_radius
    }

    /// Lecture 2.2.1's axle equations on the passive rear axle (lecture 2.2.3: the
    /// odometers are on the rear wheels).
    fn encoder_travel(&self, xi: Twist) -> Encoded {
        self.rear_axle().encoder_travel(xi)
    }

    fn reckon(&self, d: &Encoded, steer: f64) -> Twist {
        self.rear_axle().reckon(d, steer)
    }

    fn steer_angle(&self, _state: &State, input: &Input) -> f64 {
        input.steer
    }

    /// A weaving tricycle.
    fn demo(&self, t: f64) -> Command {
        Command::Tricycle {
            v: 0.4,
            steer: 0.7 * (0.4 * t).sin(),
        }
    }

    fn body(&self, drive: &DriveState) -> Body {
        let (d, r) = (self.wheelbase, self.wheel_radius);
        let steer = match drive {
            DriveState::Tricycle(s) => s.steer,
            _ => 0.0,
        };
        let hw = 0.35 * d;
        Body {
            outline: vec![(-0.1 * d, -hw), (-0.1 * d, hw), (1.1 * d, 0.0), (-0.1 * d, -hw)],
            wheels: vec![
                WheelAt::new(0.0, hw, r, 0.0),
                WheelAt::new(0.0, -hw, r, 0.0),
                WheelAt::new(d, 0.0, r, steer),
            ],
            length: 1.1 * d,
        }
    }

    fn spec(&self) -> DriveSpec {
        DriveSpec::Tricycle(self.0)
    }
}
