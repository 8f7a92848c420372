//! Four-wheel mecanum drive. The lecture (2.2.5) shows four-wheel holonomic robots (Nomad
//! XR4000, Holbos) without equations; this is the standard mecanum kinematics of
//! H. Taheri, B. Qiao, N. Ghaeminezhad, "Kinematic Model of a Four Mecanum Wheeled
//! Mobile Robot", International Journal of Computer Applications 113(3), 2015, with
//! rollers at 45° in the X configuration, l_x and l_y the half wheelbase and half track.
//!
//! Inverse (rim speeds v_i = r·ω_i, wheels front-left, front-right, rear-left, rear-right):
//! v_FL = v_x − v_y − (l_x+l_y)ω, v_FR = v_x + v_y + (l_x+l_y)ω,
//! v_RL = v_x + v_y − (l_x+l_y)ω, v_RR = v_x − v_y + (l_x+l_y)ω.
//! Forward (the least-squares inverse of the above; exact for consistent wheel speeds):
//! v_x = (v_FL+v_FR+v_RL+v_RR)/4, v_y = (−v_FL+v_FR+v_RL−v_RR)/4,
//! ω = (−v_FL+v_FR−v_RL+v_RR)/(4(l_x+l_y)). A constant body twist integrates exactly
//! ([`se2::exp`]).

use super::{body, Body, Encoded, WheelAt};
use fleetsim_proto::drive::MecanumState;
use super::{bounded, check_limit, roll, scale_to_limit, wrong_drive, DriveModel, Ik};
use crate::se2;
use fleetsim_proto::limits;
use fleetsim_proto::spec::MecanumParams;
use fleetsim_proto::{Command, DriveKind, DriveSpec, DriveState, ProtoError, Twist};
use nalgebra::Isometry2;

model_newtype!(
    /// The mecanum drive's equations over its parameters.
    Mecanum(MecanumParams)
);

/// Wheel rim speeds (m/s): front-left, front-right, rear-left, rear-right.
pub type Wheels = [f64; 4];

/// Accumulated wheel rotations (rad), same order.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct State {
    pub wheel_angles: [f64; 4],
}

impl Mecanum {
    fn lever(&self) -> f64 {
        self.half_length + self.half_width
    }

    /// Wheel speeds for a body twist (unclamped).
    pub fn wheel_speeds(&self, t: Twist) -> Wheels {
        let w = self.lever() * t.omega;
        [
            t.vx - t.vy - w,
            t.vx + t.vy + w,
            t.vx + t.vy - w,
            t.vx - t.vy + w,
        ]
    }

    /// The body twist of wheel speeds.
    pub fn body_twist(&self, v: &Wheels) -> Twist {
        Twist::new(
            (v[0] + v[1] + v[2] + v[3]) / 4.0,
            (-v[0] + v[1] + v[2] - v[3]) / 4.0,
            (-v[0] + v[1] - v[2] + v[3]) / (4.0 * self.lever()),
        )
    }
}

impl DriveModel for Mecanum {
    type Input = Wheels;
    type State = State;
    const KIND: DriveKind = DriveKind::Mecanum;
    const KINEMATIC: bool = true;
    type Prepared = ();

    fn validate(&self) -> Result<(), ProtoError> {
        bounded("wheel_radius", self.wheel_radius, limits::LENGTH)?;
        bounded("half_length", self.half_length, limits::LENGTH)?;
        bounded("half_width", self.half_width, limits::LENGTH)?;
        bounded("max_wheel_speed", self.max_wheel_speed, limits::SPEED)
    }

    fn native(&self, _: &State, cmd: &Command) -> Result<Wheels, ProtoError> {
        match *cmd {
            Command::Mecanum { wheels } => {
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
        Command::Mecanum { wheels: *v }
    }

    fn report(&self, s: &State, v: &Wheels) -> DriveState {
        DriveState::Mecanum(MecanumState {
            wheel_speeds: *v,
            wheel_angles: s.wheel_angles,
        })
    }

    const HOLONOMIC: bool = true;

    fn encoder_radius(&self) -> f64 {
        self.wheel_radius
    }

    /// The mecanum wheel equations.
    fn encoder_travel(&self, xi: Twist) -> Encoded {
        self.wheel_speeds(xi)
    }

    /// The mecanum wheel equations inverted.
    fn reckon(&self, d: &Encoded, _steer: f64) -> Twist {
        self.body_twist(d)
    }

    /// Strafing on a circle without turning.
    fn demo(&self, t: f64) -> Command {
        Command::twist(Twist::new(0.3 * (0.4 * t).cos(), 0.3 * (0.4 * t).sin(), 0.0))
    }

    fn body(&self, _drive: &DriveState) -> Body {
        let (lx, ly, r) = (self.half_length, self.half_width, self.wheel_radius);
        Body {
            outline: body::rect(lx + r, ly, 0.0),
            wheels: vec![
                WheelAt::new(lx, ly, r, 0.0),
                WheelAt::new(lx, -ly, r, 0.0),
                WheelAt::new(-lx, ly, r, 0.0),
                WheelAt::new(-lx, -ly, r, 0.0),
            ],
            length: lx + r,
        }
    }

    fn spec(&self) -> DriveSpec {
        DriveSpec::Mecanum(self.0)
    }
}
