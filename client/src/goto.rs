//! Inverse-kinematics helpers and go-to-pose controllers for every drive type.
//!
//! Every helper runs the server's own pure kinematics (`fleetsim_sim`, built
//! without its networking), so a command computed here is exactly what the server would
//! make of the same twist.
//!
//! Strategies (lecture 2.2):
//! - **rotate–drive–rotate** for robots that turn in place (differential, its torque-driven
//!   variant, synchronous, and a tricycle whose wheel reaches ±90°): turn toward the goal,
//!   drive straight to it, turn to the goal heading (lecture 2.2.1, inverse kinematics).
//! - **direct motion** for omnidirectional robots: a body twist toward the goal position
//!   and heading at once (2.2.5: x, y and θ are controlled independently).
//! - **pure pursuit with reversing** for robots with a minimum turning radius (Ackermann,
//!   a tricycle with limited steering): follow the straight line that ends at the goal
//!   along its heading; a goal passed without arriving (inside the turning circle, or
//!   approached badly) is backed away from along the line and approached again.

use crate::{ClientError, World};
use fleetsim_proto::{Command, Pose, RobotSpec, RobotState, Twist};
use fleetsim_sim::Model;
use std::collections::BTreeMap;
use std::f64::consts::PI;

/// Native command and achieved twist for a wanted body twist on this robot, exactly as
/// the server's inverse kinematics would produce them (clamped to the limits).
pub fn inverse(spec: &RobotSpec, twist: Twist) -> Result<(Command, Twist, bool), ClientError> {
    Ok(Model::new(&spec.drive)
        .map_err(ClientError::Invalid)?
        .inverse_command(twist))
}

/// Differential drive wheel speeds (v_L, v_R) for a wanted (v, ω): v ∓ ωD/2, clamped.
pub fn wheel_speeds(spec: &RobotSpec, v: f64, omega: f64) -> Result<(f64, f64), ClientError> {
    match inverse(spec, Twist::new(v, 0.0, omega))?.0 {
        Command::Wheels { left, right } => Ok((left, right)),
        other => Err(ClientError::Unreachable(format!(
            "{} robots have no wheel speeds command (got {})",
            spec.drive.kind(),
            other.type_name()
        ))),
    }
}

/// The robot's smallest turning radius (0: it turns in place).
pub fn min_turning_radius(spec: &RobotSpec) -> Result<f64, ClientError> {
    Ok(Model::new(&spec.drive)
        .map_err(ClientError::Invalid)?
        .min_turning_radius())
}

/// How close is close enough.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tolerance {
    /// Distance to the goal position (m).
    pub position: f64,
    /// Heading difference (rad).
    pub heading: f64,
}

impl Default for Tolerance {
    fn default() -> Self {
        Tolerance {
            position: 0.05,
            heading: 0.05,
        }
    }
}

/// What a controller wants next.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Action {
    /// Send this command and update again with the next state.
    Drive(Command),
    /// Within tolerance; the robot has been told to stop.
    Arrived,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Strategy {
    RotateDriveRotate,
    Direct,
    PurePursuit { r_min: f64 },
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Face,
    Drive,
    Turn,
    Forward,
    Reverse,
}

/// A go-to-pose controller for one robot: feed it states, send what it returns.
#[derive(Debug, Clone)]
pub struct GoTo {
    spec: RobotSpec,
    model: Model,
    goal: Pose,
    tol: Tolerance,
    strategy: Strategy,
    phase: Phase,
    speed: f64,
}

fn wrap(a: f64) -> f64 {
    (a + PI).rem_euclid(2.0 * PI) - PI
}

impl GoTo {
    /// A controller taking the robot of `spec` to `goal`.
    pub fn new(spec: &RobotSpec, goal: Pose, tol: Tolerance) -> Result<GoTo, ClientError> {
        goal.validate().map_err(ClientError::Invalid)?;
        let model = Model::new(&spec.drive).map_err(ClientError::Invalid)?;
        let r_min = model.min_turning_radius();
        let strategy = match spec.drive.kind() {
            _ if model.holonomic() => Strategy::Direct,
            _ if r_min > 1e-9 => Strategy::PurePursuit { r_min },
            _ => Strategy::RotateDriveRotate,
        };
        // Cruise at half of what a straight twist can reach.
        let (_, straight, _) = model.inverse_command(Twist::new(100.0, 0.0, 0.0));
        let speed = (0.5 * straight.vx).max(0.05);
        let phase = match strategy {
            Strategy::PurePursuit { .. } => Phase::Forward,
            _ => Phase::Face,
        };
        Ok(GoTo {
            spec: spec.clone(),
            model,
            goal,
            tol,
            strategy,
            phase,
            speed,
        })
    }

    pub fn goal(&self) -> Pose {
        self.goal
    }

    fn arrived(&self, p: &Pose) -> bool {
        (p.x - self.goal.x).hypot(p.y - self.goal.y) <= self.tol.position
            && wrap(p.theta - self.goal.theta).abs() <= self.tol.heading
    }

    fn twist(&self, t: Twist) -> Action {
        Action::Drive(self.model.inverse_command(t).0)
    }

    /// The next action for the robot's current state.
    pub fn update(&mut self, state: &RobotState) -> Action {
        let p = state.pose;
        if self.arrived(&p) {
            return Action::Arrived;
        }
        match self.strategy {
            Strategy::Direct => self.direct(&p),
            Strategy::RotateDriveRotate => self.rotate_drive_rotate(&p),
            Strategy::PurePursuit { r_min } => self.pure_pursuit(&p, r_min),
        }
    }

    fn direct(&self, p: &Pose) -> Action {
        let (dx, dy) = (self.goal.x - p.x, self.goal.y - p.y);
        let (s, c) = p.theta.sin_cos();
        let (bx, by) = (c * dx + s * dy, -s * dx + c * dy);
        let dist = bx.hypot(by);
        let v = (2.0 * dist).min(self.speed);
        let k = if dist > 1e-12 { v / dist } else { 0.0 };
        let omega = 2.0 * wrap(self.goal.theta - p.theta);
        self.twist(Twist::new(bx * k, by * k, omega.clamp(-1.0, 1.0)))
    }

    fn rotate_drive_rotate(&mut self, p: &Pose) -> Action {
        let (dx, dy) = (self.goal.x - p.x, self.goal.y - p.y);
        let dist = dx.hypot(dy);
        let bearing = dy.atan2(dx);
        let turn = |err: f64| Twist::new(0.0, 0.0, (2.0 * err).clamp(-1.0, 1.0));
        loop {
            match self.phase {
                Phase::Face if dist <= self.tol.position => self.phase = Phase::Turn,
                Phase::Face => {
                    let err = wrap(bearing - p.theta);
                    if err.abs() <= 0.5 * self.tol.heading {
                        self.phase = Phase::Drive;
                    } else {
                        return self.twist(turn(err));
                    }
                }
                Phase::Drive => {
                    let err = wrap(bearing - p.theta);
                    let ahead = dist * err.cos();
                    if dist <= 0.5 * self.tol.position || ahead <= 0.0 {
                        self.phase = if dist <= self.tol.position {
                            Phase::Turn
                        } else {
                            Phase::Face
                        };
                        if self.phase == Phase::Face {
                            continue;
                        }
                    } else {
                        let v = (1.5 * ahead).min(self.speed);
                        return self.twist(Twist::new(v, 0.0, 2.0 * err * v.min(1.0)));
                    }
                }
                Phase::Turn => {
                    if dist > self.tol.position {
                        self.phase = Phase::Face;
                        continue;
                    }
                    return self.twist(turn(wrap(self.goal.theta - p.theta)));
                }
                Phase::Forward | Phase::Reverse => self.phase = Phase::Face,
            }
        }
    }

    fn pure_pursuit(&mut self, p: &Pose, r_min: f64) -> Action {
        // The approach line ends at the goal, along the goal heading.
        let (uy, ux) = self.goal.theta.sin_cos();
        let (rx, ry) = (p.x - self.goal.x, p.y - self.goal.y);
        let along = rx * ux + ry * uy;
        let back_to = -(3.0 * r_min).max(4.0 * self.tol.position);
        match self.phase {
            Phase::Forward if along > 0.0 => self.phase = Phase::Reverse,
            Phase::Reverse if along < back_to => self.phase = Phase::Forward,
            Phase::Forward | Phase::Reverse => {}
            _ => self.phase = Phase::Forward,
        }
        let look = r_min.max(2.0 * self.tol.position);
        let (target, dir) = match self.phase {
            Phase::Reverse => (along - look, -1.0),
            _ => ((along + look).min(0.0), 1.0),
        };
        let (gx, gy) = (self.goal.x + target * ux, self.goal.y + target * uy);
        // The target in the robot frame, and the pure-pursuit curvature 2·l_y/l².
        let (s, c) = p.theta.sin_cos();
        let (dx, dy) = (gx - p.x, gy - p.y);
        let (lx, ly) = (c * dx + s * dy, -s * dx + c * dy);
        let l2 = lx * lx + ly * ly;
        let mut kappa = if l2 > 1e-12 { 2.0 * ly / l2 } else { 0.0 };
        if lx * dir < 0.0 {
            // The target is on the wrong side for this direction: turn as hard as allowed.
            kappa = ly.signum() / r_min;
        }
        let dist = rx.hypot(ry);
        let v = dir * (1.0 * dist + 0.1).min(self.speed);
        self.twist(Twist::new(v, 0.0, kappa * v))
    }

    /// The robot's spec.
    pub fn spec(&self) -> &RobotSpec {
        &self.spec
    }
}

/// A robot stalled at a contact that its last control period did not move: the
/// controller, which plans around nothing, would push on into it.
fn stuck(before: &RobotState, now: &RobotState) -> bool {
    now.stalled && before.stalled && now.pose == before.pose
}

/// Control periods a robot may stand [`stuck`] (in lockstep) before it is given up.
const STUCK_PERIODS: u32 = 3;

/// Wall time a robot may stand [`stuck`] (in real time) before it is given up.
const STUCK_FOR: std::time::Duration = std::time::Duration::from_secs(1);

/// [`ClientError::Unreachable`] for a robot stuck at a contact.
fn stalled_at(id: &str, s: &RobotState) -> ClientError {
    ClientError::Unreachable(format!(
        "robot {id:?} is stalled at {} at ({:.3}, {:.3}, {:.3}); the go-to controller does not plan around obstacles",
        fleetsim_proto::limits::echo_ids(&s.contacts),
        s.pose.x,
        s.pose.y,
        s.pose.theta
    ))
}

/// Drive robot `id` of a lockstep world to `goal`: one `step` round trip per control
/// period of `steps_per_update` steps, at most `max_steps` steps. Returns the final state,
/// or [`ClientError::Unreachable`] (also once the robot has stood stalled at a contact,
/// unmoved, for [`STUCK_PERIODS`] periods). A robot given up is stopped (a `stop`
/// command, no step taken), as one that arrived is.
pub async fn goto_lockstep(
    world: &World,
    id: &str,
    goal: Pose,
    tol: Tolerance,
    steps_per_update: u32,
    max_steps: u32,
) -> Result<RobotState, ClientError> {
    let info = world.robot(id)?.info().await?;
    let mut ctl = GoTo::new(&info.spec, goal, tol)?;
    let mut state = info.state;
    let mut taken = 0;
    let mut stuck_for = 0;
    while taken < max_steps {
        let cmd = match ctl.update(&state) {
            Action::Arrived => {
                world
                    .step(1, BTreeMap::from([(id.to_string(), Command::Stop {})]))
                    .await?;
                return Ok(state);
            }
            Action::Drive(cmd) => cmd,
        };
        let states = world
            .step_states(steps_per_update, BTreeMap::from([(id.to_string(), cmd)]))
            .await?;
        taken += steps_per_update;
        let now = states
            .into_iter()
            .find(|s| s.id == id)
            .ok_or_else(|| ClientError::Unreachable(format!("robot {id:?} disappeared")))?;
        stuck_for = if stuck(&state, &now) {
            stuck_for + 1
        } else {
            0
        };
        state = now;
        if stuck_for >= STUCK_PERIODS {
            return given_up(world, id, stalled_at(id, &state)).await;
        }
    }
    let e = ClientError::Unreachable(format!(
        "robot {id:?} did not reach ({:.3}, {:.3}, {:.3}) within {max_steps} steps; it is at ({:.3}, {:.3}, {:.3})",
        goal.x, goal.y, goal.theta, state.pose.x, state.pose.y, state.pose.theta
    ));
    given_up(world, id, e).await
}

/// `e`, once robot `id` of a lockstep world is stopped: no time passes there between
/// requests, so nothing else would stop the robot a goto gives up on.
async fn given_up(world: &World, id: &str, e: ClientError) -> Result<RobotState, ClientError> {
    world
        .robot(id)?
        .stop_and_see(std::time::Duration::from_secs(3))
        .await?;
    Err(e)
}

/// Drive robot `id` of a real-time world to `goal`, updating on each published state,
/// for at most `timeout` (and given up once it has stood stalled at a contact, unmoved,
/// for [`STUCK_FOR`]). The robot is held under a controller liveliness token.
pub async fn goto_realtime(
    world: &World,
    id: &str,
    goal: Pose,
    tol: Tolerance,
    timeout: std::time::Duration,
) -> Result<RobotState, ClientError> {
    let robot = world.robot(id)?;
    let info = robot.info().await?;
    let mut ctl = GoTo::new(&info.spec, goal, tol)?;
    let mut states = robot.states().await?;
    let control = robot.control().await?;
    let run = async {
        let mut last = info.state;
        let mut stuck_since: Option<tokio::time::Instant> = None;
        loop {
            match ctl.update(&last) {
                Action::Arrived => {
                    control.stop().await?;
                    return Ok(last);
                }
                Action::Drive(cmd) => control.send(&cmd).await?,
            }
            match states.next().await {
                Some(Ok(s)) => {
                    stuck_since = match (stuck(&last, &s), stuck_since) {
                        (true, Some(t)) => Some(t),
                        (true, None) => Some(tokio::time::Instant::now()),
                        (false, _) => None,
                    };
                    last = s;
                    if stuck_since.is_some_and(|t| t.elapsed() >= STUCK_FOR) {
                        return Err(stalled_at(id, &last));
                    }
                }
                Some(Err(e)) => return Err(e),
                None => return Err(ClientError::Unreachable("the session closed".into())),
            }
        }
    };
    let result = tokio::time::timeout(timeout, run)
        .await
        .unwrap_or_else(|_| {
            Err(ClientError::Unreachable(format!(
                "robot {id:?} did not reach the goal within {} s",
                timeout.as_secs_f64()
            )))
        });
    let _ = control.stop().await;
    let _ = control.release().await;
    result
}
