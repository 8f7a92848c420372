//! Built-in demo motions: something characteristic for every drive type.

use fleetsim_proto::{Command, DriveKind, RobotSpec, Twist};

/// The demo's command for a robot at wall time `t` (s).
pub fn command(spec: &RobotSpec, t: f64) -> Command {
    match spec.drive.kind() {
        // a steady circle from unequal wheel speeds
        DriveKind::Differential => Command::Wheels {
            left: 0.3,
            right: 0.5,
        },
        // steady-state torques for a gentle arc, through the dynamics' time constants
        DriveKind::DiffDynamics => Command::twist(Twist::new(0.3, 0.0, 0.4)),
        // rolling with a swinging steering rate
        DriveKind::Synchronous => Command::Synchronous {
            v: 0.4,
            omega: 0.8 * (0.5 * t).sin(),
        },
        // a weaving tricycle
        DriveKind::Tricycle => Command::Tricycle {
            v: 0.4,
            steer: 0.7 * (0.4 * t).sin(),
        },
        // a slalom, the steering set-point tracked at the rate limit
        DriveKind::Ackermann => Command::Ackermann {
            v: 0.6,
            steer: 0.5 * (0.5 * t).sin(),
        },
        // translating on a circle while spinning
        DriveKind::Omni3 => Command::twist(Twist::new(
            0.3 * (0.5 * t).cos(),
            0.3 * (0.5 * t).sin(),
            0.4,
        )),
        // strafing on a circle without turning
        DriveKind::Mecanum => Command::twist(Twist::new(
            0.3 * (0.4 * t).cos(),
            0.3 * (0.4 * t).sin(),
            0.0,
        )),
    }
}
