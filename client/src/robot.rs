//! [`Robot`] handles with typed commands, and [`Controller`] liveliness.

use crate::client::World;
use crate::subscription::Subscription;
use crate::ClientError;
use fleetsim_proto::codec::{self, JSON_ENCODING};
use fleetsim_proto::keys::RobotTopic;
use fleetsim_proto::spec::validate_id;
use fleetsim_proto::{Command, ErrorCode, ProtoError, RobotState, Twist};
use zenoh::bytes::Encoding;
use zenoh::liveliness::LivelinessToken;

/// A handle on one robot of a world.
#[derive(Debug, Clone)]
pub struct Robot {
    world: World,
    id: String,
    cmd_key: String,
}

impl Robot {
    pub(crate) fn new(world: World, id: &str) -> Result<Robot, ClientError> {
        validate_id(id).map_err(ClientError::Invalid)?;
        Ok(Robot {
            cmd_key: world.keys.robot(id, RobotTopic::Cmd),
            id: id.to_string(),
            world,
        })
    }

    pub fn id(&self) -> &str {
        &self.id
    }

    pub fn world(&self) -> &World {
        &self.world
    }

    /// Put a command (fire and forget; errors come back on the events key). It carries
    /// this session's [tag](World::tag), so it passes the interlock of a robot this
    /// session controls ([`Robot::control`]).
    pub async fn send(&self, cmd: &Command) -> Result<(), ClientError> {
        cmd.validate().map_err(ClientError::Invalid)?;
        self.world
            .session
            .put(&self.cmd_key, codec::encode(cmd))
            .encoding(Encoding::from(JSON_ENCODING))
            .attachment(self.world.tag())
            .await?;
        Ok(())
    }

    /// Stop the robot and see it stand: `stop` is sent again until the robot's state
    /// shows it at rest, for at most `within` (a put sent just before its session closes
    /// may never leave it; in lockstep nothing else stops a robot). Whether it was seen
    /// at rest.
    pub async fn stop_and_see(&self, within: std::time::Duration) -> Result<bool, ClientError> {
        let end = tokio::time::Instant::now() + within;
        loop {
            self.stop().await?;
            let t = self.state().await?.twist;
            if t.vx == 0.0 && t.vy == 0.0 && t.omega == 0.0 {
                return Ok(true);
            }
            if tokio::time::Instant::now() >= end {
                return Ok(false);
            }
            tokio::time::sleep(std::time::Duration::from_millis(50)).await;
        }
    }

    /// Every drive: a body twist (robot frame), through the drive's inverse kinematics.
    pub async fn twist(&self, vx: f64, vy: f64, omega: f64) -> Result<(), ClientError> {
        self.send(&Command::twist(Twist::new(vx, vy, omega))).await
    }

    /// Every drive: stop.
    pub async fn stop(&self) -> Result<(), ClientError> {
        self.send(&Command::Stop {}).await
    }

    /// `differential`: wheel rim speeds (m/s).
    pub async fn wheels(&self, left: f64, right: f64) -> Result<(), ClientError> {
        self.send(&Command::Wheels { left, right }).await
    }

    /// `diff_dynamics`: wheel torques (N·m).
    pub async fn torques(&self, left: f64, right: f64) -> Result<(), ClientError> {
        self.send(&Command::Torques { left, right }).await
    }

    /// `synchronous`: rolling speed and steering rate.
    pub async fn synchronous(&self, v: f64, omega: f64) -> Result<(), ClientError> {
        self.send(&Command::Synchronous { v, omega }).await
    }

    /// `tricycle`: front wheel speed and steering angle.
    pub async fn tricycle(&self, v: f64, steer: f64) -> Result<(), ClientError> {
        self.send(&Command::Tricycle { v, steer }).await
    }

    /// `ackermann`: speed and steering-angle set-point.
    pub async fn ackermann(&self, v: f64, steer: f64) -> Result<(), ClientError> {
        self.send(&Command::Ackermann { v, steer }).await
    }

    /// `ackermann`: speed and steering rate.
    pub async fn ackermann_rate(&self, v: f64, steer_rate: f64) -> Result<(), ClientError> {
        self.send(&Command::AckermannRate { v, steer_rate }).await
    }

    /// `omni3`: three wheel rim speeds.
    pub async fn omni3(&self, wheels: [f64; 3]) -> Result<(), ClientError> {
        self.send(&Command::Omni3 { wheels }).await
    }

    /// `mecanum`: four wheel rim speeds (FL, FR, RL, RR).
    pub async fn mecanum(&self, wheels: [f64; 4]) -> Result<(), ClientError> {
        self.send(&Command::Mecanum { wheels }).await
    }

    /// The robot's current spec and state, asked of the servers.
    pub async fn info(&self) -> Result<fleetsim_proto::control::RobotInfo, ClientError> {
        let mut infos = self.world.robots(&format!("id={}", self.id)).await?;
        infos.pop().ok_or_else(|| {
            ClientError::Server(ProtoError::new(
                ErrorCode::UnknownRobot,
                format!("no robot {:?}", self.id),
            ))
        })
    }

    /// The robot's current state, asked of the servers.
    pub async fn state(&self) -> Result<RobotState, ClientError> {
        Ok(self.info().await?.state)
    }

    /// A stream of this robot's published states.
    pub async fn states(&self) -> Result<Subscription<RobotState>, ClientError> {
        self.world.states_of(&self.id).await
    }

    /// A stream of this robot's odometry (its spec must ask for `odometry`).
    pub async fn odometry(&self) -> Result<Subscription<fleetsim_proto::OdomState>, ClientError> {
        self.world.odometry_of(&self.id).await
    }

    /// Declare this session the robot's controller: while the returned [`Controller`]
    /// lives, a liveliness token `robot/<id>/controller/<tag>` says so, and the server
    /// refuses other sessions' commands (`not_controller`); when it is dropped, or this
    /// process dies or loses its link, the server stops the robot at once.
    ///
    /// A robot another session controls is refused (`not_controller`, naming its tag):
    /// the server says who holds it (the `robots` reply's `controllers`), since peers
    /// need not see each other's tokens. Two sessions that ask at the same moment may
    /// both get it (PROTOCOL.md §3: all live tokens are controllers).
    pub async fn control(&self) -> Result<Controller, ClientError> {
        let tag = self.world.tag();
        let held: Vec<String> = self
            .info()
            .await?
            .controllers
            .into_iter()
            .filter(|t| *t != tag)
            .collect();
        if !held.is_empty() {
            return Err(ClientError::Server(ProtoError::new(
                ErrorCode::NotController,
                format!(
                    "robot {:?} is controlled by another session (token {}): it has the \
                     robot to itself until it lets go",
                    self.id,
                    fleetsim_proto::limits::echo(&held.join(","))
                ),
            )));
        }
        let token = self
            .world
            .session
            .liveliness()
            .declare_token(self.world.keys.controller(&self.id, &self.world.tag()))
            .await?;
        Ok(Controller {
            robot: self.clone(),
            token: Some(token),
        })
    }
}

/// A robot driven under a controller liveliness token; derefs to [`Robot`].
#[derive(Debug)]
pub struct Controller {
    robot: Robot,
    token: Option<LivelinessToken>,
}

impl Controller {
    /// Give up control explicitly (the server stops the robot).
    pub async fn release(mut self) -> Result<(), ClientError> {
        if let Some(t) = self.token.take() {
            t.undeclare().await?;
        }
        Ok(())
    }
}

impl std::ops::Deref for Controller {
    type Target = Robot;
    fn deref(&self) -> &Robot {
        &self.robot
    }
}
