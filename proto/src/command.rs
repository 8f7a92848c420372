//! Commands: each drive's native inputs, the universal body twist, and stop.
//!
//! A command holds until it is replaced (or the robot's command timeout stops it).

use crate::error::{finite, ProtoError};
use serde::{Deserialize, Serialize};

/// A body twist in the robot frame: v_x forward, v_y to the left (m/s), ω
/// counter-clockwise (rad/s).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Twist {
    #[serde(default)]
    pub vx: f64,
    #[serde(default)]
    pub vy: f64,
    #[serde(default)]
    pub omega: f64,
}

impl Twist {
    pub const ZERO: Twist = Twist {
        vx: 0.0,
        vy: 0.0,
        omega: 0.0,
    };

    pub const fn new(vx: f64, vy: f64, omega: f64) -> Self {
        Twist { vx, vy, omega }
    }

    /// Finite and each |component| ≤ [`crate::limits::TWIST`].
    #[inline]
    pub fn validate(&self) -> Result<(), ProtoError> {
        use crate::limits::TWIST;
        // The common case in one test (NaN fails `<=`: it takes the checks that name it).
        if self.vx.abs() <= TWIST && self.vy.abs() <= TWIST && self.omega.abs() <= TWIST {
            return Ok(());
        }
        self.refusal()
    }

    /// The error [`Twist::validate`] reports, naming the first component at fault.
    #[cold]
    #[inline(never)]
    fn refusal(&self) -> Result<(), ProtoError> {
        use crate::limits::TWIST;
        crate::error::within("vx", self.vx, TWIST)?;
        crate::error::within("vy", self.vy, TWIST)?;
        crate::error::within("omega", self.omega, TWIST)
    }
}

/// A command for one robot, tagged by `type`. Native commands must match the robot's
/// drive type; `twist` and `stop` are accepted by every robot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, strum::IntoStaticStr)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
#[strum(serialize_all = "snake_case")]
pub enum Command {
    /// Every drive: all actuators to rest (zero speeds; torques to zero for
    /// `diff_dynamics`; steering angles hold). An empty struct variant so that extra
    /// fields are rejected as everywhere else.
    Stop {},
    /// Every drive: the wanted body twist, turned into native inputs by the drive's
    /// inverse kinematics and clamped to its limits (see the state's `saturated`).
    Twist {
        #[serde(default)]
        vx: f64,
        #[serde(default)]
        vy: f64,
        #[serde(default)]
        omega: f64,
    },
    /// `differential`: wheel rim speeds v_L, v_R (m/s).
    Wheels { left: f64, right: f64 },
    /// `diff_dynamics`: wheel torques τ_L, τ_R (N·m).
    Torques { left: f64, right: f64 },
    /// `synchronous`: rolling speed v (m/s) and steering rate ω (rad/s).
    Synchronous { v: f64, omega: f64 },
    /// `tricycle`: front wheel speed v_p (m/s) and steering angle α (rad).
    Tricycle { v: f64, steer: f64 },
    /// `ackermann`: front-wheel speed v (m/s) and a steering-angle set-point α (rad),
    /// tracked at the robot's `max_steer_rate`.
    Ackermann { v: f64, steer: f64 },
    /// `ackermann`: front-wheel speed v (m/s) and steering rate α̇ (rad/s), the
    /// lecture's inputs (u₁, u₂); α stops at ±`max_steer_angle`.
    AckermannRate { v: f64, steer_rate: f64 },
    /// `omni3`: wheel rim speeds v₁, v₂, v₃ (m/s).
    Omni3 { wheels: [f64; 3] },
    /// `mecanum`: wheel rim speeds (m/s), front-left, front-right, rear-left, rear-right.
    Mecanum { wheels: [f64; 4] },
}

impl Command {
    pub fn twist(t: Twist) -> Self {
        Command::Twist {
            vx: t.vx,
            vy: t.vy,
            omega: t.omega,
        }
    }

    /// The `type` tag as sent on the wire.
    pub fn type_name(&self) -> &'static str {
        self.into()
    }

    /// Finite numbers only. Limits depend on the robot and are checked by its model.
    pub fn validate(&self) -> Result<(), ProtoError> {
        match *self {
            Command::Stop {} => Ok(()),
            Command::Twist { vx, vy, omega } => Twist { vx, vy, omega }.validate(),
            Command::Wheels { left, right } | Command::Torques { left, right } => {
                finite("left", left)?;
                finite("right", right)
            }
            Command::Synchronous { v, omega } => {
                finite("v", v)?;
                finite("omega", omega)
            }
            Command::Tricycle { v, steer } | Command::Ackermann { v, steer } => {
                finite("v", v)?;
                finite("steer", steer)
            }
            Command::AckermannRate { v, steer_rate } => {
                finite("v", v)?;
                finite("steer_rate", steer_rate)
            }
            Command::Omni3 { wheels } => wheels.iter().try_for_each(|w| finite("wheels", *w)),
            Command::Mecanum { wheels } => wheels.iter().try_for_each(|w| finite("wheels", *w)),
        }
    }
}
