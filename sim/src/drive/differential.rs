//! Differential drive, lecture 2.2.1: two wheels on one axle, each with its own motor.
//!
//! Forward kinematics (lecture 2.2.1): v = (v_R + v_L)/2, ω = (v_R − v_L)/D,
//! R = (D/2)(v_R + v_L)/(v_R − v_L). Exact step: rotation about the ICC by ω·Δt
//! ([`se2::exp`]); constant inputs from the origin give the lecture's closed form (**).
//! Inverse kinematics: v_R = v + ωD/2, v_L = v − ωD/2.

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
        DriveState::Differential {
            wheel_speeds: [w.left, w.right],
            wheel_angles: s.wheel_angles,
        }
    }

    fn spec(&self) -> DriveSpec {
        DriveSpec::Differential(self.0)
    }
}
