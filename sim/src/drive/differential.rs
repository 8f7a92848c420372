//! Differential drive, lecture 2.2.1: two wheels on one axle, each with its own motor.
//!
//! Forward kinematics (lecture 2.2.1): v = (v_R + v_L)/2, ω = (v_R − v_L)/D,
//! R = (D/2)(v_R + v_L)/(v_R − v_L). Exact step: rotation about the ICC by ω·Δt
//! ([`se2::exp`]); constant inputs from the origin give the lecture's closed form (**).
//! Inverse kinematics: v_R = v + ωD/2, v_L = v − ωD/2.

use super::{body, encoded, Body, Encoded};
use fleetsim_proto::drive::DifferentialState;
use super::{bounded, check_limit, roll, scale_to_limit, wrong_drive, DriveModel, Ik};
use crate::se2;
use fleetsim_proto::limits;
use fleetsim_proto::spec::DifferentialParams;
use fleetsim_proto::{Command, DriveKind, DriveSpec, DriveState, ProtoError, Twist};
use nalgebra::Isometry2;

/// Wheel rim speeds v_L, v_R (m/s).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Wheels {
    pub left: f64,
    pub right: f64,
}

model_newtype!(
    /// The differential drive's equations over its parameters.
    Differential(DifferentialParams)
);

/// Accumulated wheel rotations (rad), left and right.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct State {
    pub wheel_angles: [f64; 2],
}

impl Differential {
    /// Two wheels of radius `radius` on an axle of track `track` with no speed limit: the
    /// kinematics of any robot's encoded wheel pair (a tricycle's or car's rear axle).
    pub fn axle(track: f64, radius: f64) -> Differential {
        Differential(DifferentialParams {
            wheel_separation: track,
            wheel_radius: radius,
            max_wheel_speed: f64::INFINITY,
        })
    }

    /// Lecture 2.2.1: v = (v_R + v_L)/2, ω = (v_R − v_L)/D.
    pub fn body_twist(&self, w: &Wheels) -> Twist {
        Twist::new(
            (w.right + w.left) / 2.0,
            0.0,
            (w.right - w.left) / self.wheel_separation,
        )
    }

    /// Lecture 2.2.1: v_R = v + ωD/2, v_L = v − ωD/2 (unclamped).
    pub fn wheel_speeds(&self, v: f64, omega: f64) -> Wheels {
        let half = omega * self.wheel_separation / 2.0;
        Wheels {
            left: v - half,
            right: v + half,
        }
    }

    /// Lecture 2.2.1: R = (D/2)(v_R + v_L)/(v_R − v_L), the signed distance from the axle
    /// midpoint to the ICC (infinite for v_L = v_R, 0 for v_L = −v_R).
    pub fn turning_radius(&self, w: &Wheels) -> f64 {
        self.wheel_separation / 2.0 * (w.right + w.left) / (w.right - w.left)
    }
}

impl DriveModel for Differential {
    type Input = Wheels;
    type State = State;
    const KIND: DriveKind = DriveKind::Differential;
    const KINEMATIC: bool = true;
    type Prepared = ();

    fn validate(&self) -> Result<(), ProtoError> {
        bounded("wheel_separation", self.wheel_separation, limits::LENGTH)?;
        bounded("wheel_radius", self.wheel_radius, limits::LENGTH)?;
        bounded("max_wheel_speed", self.max_wheel_speed, limits::SPEED)
    }

    fn native(&self, _: &State, cmd: &Command) -> Result<Wheels, ProtoError> {
        match *cmd {
            Command::Wheels { left, right } => {
                check_limit("wheels", &[left, right], self.max_wheel_speed)?;
                Ok(Wheels { left, right })
            }
            _ => Err(wrong_drive(Self::KIND, cmd)),
        }
    }

    fn forward(&self, _: &State, w: &Wheels) -> Twist {
        self.body_twist(w)
    }

    fn inverse(&self, _: &State, t: Twist) -> Ik<Wheels> {
        let w = self.wheel_speeds(t.vx, t.omega);
        let [left, right] = scale_to_limit([w.left, w.right], self.max_wheel_speed);
        let w = Wheels { left, right };
        Ik::new(w, t, self.body_twist(&w))
    }

    #[inline]
    fn step(&self, pose: &mut Isometry2<f64>, s: &mut State, w: &Wheels, dt: f64) {
        se2::compose(pose, &se2::exp(self.body_twist(w), dt));
        roll(
            &mut s.wheel_angles,
            &[w.left, w.right],
            dt,
            self.wheel_radius,
        );
    }

    fn roll_steady(&self, s: &mut State, w: &Wheels, t: f64) {
        roll(
            &mut s.wheel_angles,
            &[w.left, w.right],
            t,
            self.wheel_radius,
        );
    }

    fn command(&self, _: &State, w: &Wheels) -> Command {
        Command::Wheels {
            left: w.left,
            right: w.right,
        }
    }

    fn report(&self, s: &State, w: &Wheels) -> DriveState {
        DriveState::Differential(DifferentialState {
            wheel_speeds: [w.left, w.right],
            wheel_angles: s.wheel_angles,
        })
    }

    fn encoder_radius(&self) -> f64 {
        self.wheel_radius
    }

    /// Lecture 2.2.1, v_R,L = v ± ωD/2, on the drive's own wheels.
    fn encoder_travel(&self, xi: Twist) -> Encoded {
        let w = self.wheel_speeds(xi.vx, xi.omega);
        encoded([w.left, w.right])
    }

    /// Lecture 2.2.1, v = (v_R + v_L)/2, ω = (v_R − v_L)/D.
    fn reckon(&self, d: &Encoded, _steer: f64) -> Twist {
        self.body_twist(&Wheels {
            left: d[0],
            right: d[1],
        })
    }

    /// A steady circle from unequal wheel speeds.
    fn demo(&self, _t: f64) -> Command {
        Command::Wheels {
            left: 0.3,
            right: 0.5,
        }
    }

    fn body(&self, _drive: &DriveState) -> Body {
        let (d, r) = (self.wheel_separation, self.wheel_radius);
        Body {
            outline: body::rect(0.4 * d, 0.5 * d, 0.0),
            wheels: body::axle(d, r),
            length: 0.5 * d,
        }
    }

    fn spec(&self) -> DriveSpec {
        DriveSpec::Differential(self.0)
    }
}
