//! Simulated wheel encoders with the lecture's odometry error sources (2.2) and a
//! dead-reckoning estimator per drive type.
//!
//! Each step, for a robot with odometry:
//! 1. The ground truth's motion over the step is the arc ξ = [`se2::log`] of the model's
//!    body displacement (exactly the held twist × dt for a kinematic drive).
//! 2. Each encoded wheel's true rim travel s_i follows from ξ by the drive's own inverse
//!    kinematics (the same function the model uses; see
//!    [`DriveModel::encoder_travel`](crate::DriveModel::encoder_travel), in each
//!    drive's own file).
//! 3. The error model turns it into the wheel's rotation: longitudinal slip
//!    s_i·(1 + λ_i) with λ_i = `slip_accel`·a_i·sign(v_i) (more rotation than ground
//!    while speeding up, less while braking), plus noise of deviation `noise`·√|s_i|.
//!    The encoder counts N_i = ⌊φ_i·C_e/2π⌋ of the accumulated rotation φ_i.
//! 4. Dead reckoning: each wheel's new counts give the travel
//!    d_i = 2π·ΔN_i·R_e/C_e (lecture 2.2.2) with the radius the odometry assumes,
//!    R_e = r·(1 + ε_i); the drive's forward kinematics turns the d_i into a body
//!    displacement, which moves the estimate by the same exact arc ([`se2::exp`]) the
//!    models step with.
//! 5. Lateral slip moves the ground truth sideways, unseen by the wheels: outward in a
//!    turn by `slip_lateral`·(ω × v)·dt, plus noise of deviation `lateral_noise`·√|s|.
//!
//! Random draws come from a per-robot stream (SplitMix64 seeded from the world seed and
//! the robot id), so runs repeat bit for bit for any thread count.

use super::drive::{Model, SteerSensor, MAX_ENCODERS};
use super::rng::Rng;
use super::se2;
use fleetsim_proto::{EncoderCounts, OdomState, OdometrySpec, Pose, Twist};
use nalgebra::{Isometry2, Translation2};
use std::f64::consts::TAU;

/// The seed of robot `id`'s stream in a world seeded `world_seed`.
pub fn robot_seed(world_seed: u64, id: &str) -> u64 {
    // FNV-1a of the id, mixed with the world seed.
    let h = id.bytes().fold(0xCBF2_9CE4_8422_2325u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01B3)
    });
    Rng(world_seed ^ h.rotate_left(17)).next()
}

/// One robot's encoders, error model and dead-reckoning estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct Odometry {
    spec: OdometrySpec,
    /// How many wheels carry an encoder.
    wheels: usize,
    steer: SteerSensor,
    /// True wheel radius r (the model's).
    radius: f64,
    /// The radius the odometry assumes per wheel, r·(1 + ε_i).
    assumed: [f64; MAX_ENCODERS],
    /// What each step changes.
    s: Sensed,
    /// The last step observed, until anything else changes the estimate, with the
    /// sensed state before it, so that a contact can take the step back
    /// ([`Odometry::retake`]).
    last: Option<Observed>,
}

/// The part of the odometry that each step changes.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Sensed {
    rng: Rng,
    /// Accumulated measured wheel rotations φ_i (rad), slip and noise included.
    rotation: [f64; MAX_ENCODERS],
    counts: [i64; MAX_ENCODERS],
    /// True rim speeds of the last step, for the acceleration.
    speed: [f64; MAX_ENCODERS],
    /// Synchronous: accumulated steering rotation (rad).
    steer_rotation: f64,
    steer_count: i64,
    /// The estimate of `world_from_robot`.
    estimate: Isometry2<f64>,
}

/// An observed step: where it began, how long it was, and the sensed state before it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Observed {
    before: Isometry2<f64>,
    dt: f64,
    sensed: Sensed,
}

impl Odometry {
    /// Encoders on `model`, at rest at `pose` (the estimate starts there), drawing from
    /// the stream `seed` unless the spec names its own.
    pub fn new(spec: &OdometrySpec, model: &Model, pose: Isometry2<f64>, seed: u64) -> Self {
        let (wheels, radius, steer) = (
            model.encoder_count(),
            model.encoder_radius(),
            model.steer_sensor(),
        );
        let mut assumed = [radius; MAX_ENCODERS];
        for (i, a) in assumed.iter_mut().enumerate() {
            *a *= 1.0 + spec.radius_error_of(i);
        }
        let mut o = Odometry {
            spec: spec.clone(),
            wheels,
            steer,
            radius,
            assumed,
            s: Sensed {
                rng: Rng(spec.seed.unwrap_or(seed)),
                rotation: [0.0; MAX_ENCODERS],
                counts: [0; MAX_ENCODERS],
                speed: [0.0; MAX_ENCODERS],
                steer_rotation: 0.0,
                steer_count: 0,
                estimate: pose,
            },
            last: None,
        };
        if o.steer == SteerSensor::Absolute {
            o.s.steer_count = o.quantise_steer(model.steer_angle());
        }
        o
    }

    pub fn spec(&self) -> &OdometrySpec {
        &self.spec
    }

    pub fn estimate(&self) -> &Isometry2<f64> {
        &self.s.estimate
    }

    /// Set the estimate (encoder counts keep counting).
    pub fn reset(&mut self, pose: Isometry2<f64>) {
        self.s.estimate = pose;
        self.last = None;
    }

    /// Take the last observed step back and sense instead the motion from where it began
    /// to `pose`, where a contact stopped the robot short of the step's end: the encoders
    /// count what the wheels rolled up to the contact (its lateral slip is not added
    /// again: the contact placed the robot). The same random draws as the step's, for
    /// the wheels. Nothing to take back (no step observed since the estimate was last
    /// set): nothing changes.
    pub fn retake(&mut self, model: &Model, pose: &Isometry2<f64>) {
        let Some(o) = self.last else {
            return;
        };
        self.s = o.sensed;
        self.sense(model, &o.before, pose, o.dt);
    }

    fn quantise_steer(&self, angle: f64) -> i64 {
        (angle * f64::from(self.spec.steer_counts_per_rev) / TAU).round() as i64
    }

    /// Sense one step: the model has moved the ground truth from `before` to `pose` in
    /// `dt`; update the encoders and the estimate, and add the lateral slip to `pose`.
    pub fn observe(
        &mut self,
        model: &Model,
        before: &Isometry2<f64>,
        pose: &mut Isometry2<f64>,
        dt: f64,
    ) {
        self.last = Some(Observed {
            before: *before,
            dt,
            sensed: self.s,
        });
        let xi = self.sense(model, before, pose, dt);
        self.slide(xi, dt, pose);
    }

    /// Steps 1–4 of [`Odometry::observe`] (the module documentation) for the motion from
    /// `before` to `pose` in `dt`; the motion's arc ξ.
    fn sense(
        &mut self,
        model: &Model,
        before: &Isometry2<f64>,
        pose: &Isometry2<f64>,
        dt: f64,
    ) -> Twist {
        let xi = se2::log(&(before.inverse() * *pose));
        let travel = model.encoder_travel(xi);
        let per_count = TAU / f64::from(self.spec.counts_per_rev);
        let mut measured = [0.0; MAX_ENCODERS];
        for i in 0..self.wheels {
            let s = travel[i];
            let v = s / dt;
            let a = (v - self.s.speed[i]) / dt;
            self.s.speed[i] = v;
            let mut rolled = s;
            if self.spec.slip_accel > 0.0 {
                rolled += s * (self.spec.slip_accel * a * v.signum()).clamp(-1.0, 1.0);
            }
            if self.spec.noise > 0.0 {
                rolled += self.spec.noise * s.abs().sqrt() * self.s.rng.normal();
            }
            self.s.rotation[i] += rolled / self.radius;
            let n = (self.s.rotation[i] / per_count).floor() as i64;
            measured[i] = (n - self.s.counts[i]) as f64 * per_count * self.assumed[i];
            self.s.counts[i] = n;
        }
        let steer = match self.steer {
            SteerSensor::Incremental => {
                let per = TAU / f64::from(self.spec.steer_counts_per_rev);
                self.s.steer_rotation += xi.omega;
                let n = (self.s.steer_rotation / per).floor() as i64;
                let d = (n - self.s.steer_count) as f64 * per;
                self.s.steer_count = n;
                d
            }
            SteerSensor::Absolute => {
                self.s.steer_count = self.quantise_steer(model.steer_angle());
                0.0
            }
            SteerSensor::None => 0.0,
        };
        se2::compose(
            &mut self.s.estimate,
            &se2::exp(model.reckon(&measured, steer), 1.0),
        );
        xi
    }

    /// Lateral slip: move the ground truth sideways, outward in a turn.
    fn slide(&mut self, xi: Twist, dt: f64, pose: &mut Isometry2<f64>) {
        let (k, sigma) = (self.spec.slip_lateral, self.spec.lateral_noise);
        if k == 0.0 && sigma == 0.0 {
            return;
        }
        // −k·(ω ẑ × v)·dt, the centripetal acceleration ω ẑ × v, with v·dt = (ξx, ξy)
        // and ω·dt = ξθ.
        let kw = k * xi.omega / dt;
        let (mut dx, mut dy) = (kw * xi.vy, -kw * xi.vx);
        let dist = xi.vx.hypot(xi.vy);
        if sigma > 0.0 && dist > 0.0 {
            let n = sigma * dist.sqrt() * self.s.rng.normal();
            dx += -xi.vy / dist * n;
            dy += xi.vx / dist * n;
        }
        *pose *= Translation2::new(dx, dy);
    }

    /// The message for `robot/<id>/odom`, beside the ground truth `truth`.
    pub fn state(&self, id: &str, time: f64, truth: &Isometry2<f64>) -> OdomState {
        let e = truth.translation.vector - self.s.estimate.translation.vector;
        let encoders = self.spec.encoders.then(|| EncoderCounts {
            wheels: self.s.counts[..self.wheels].to_vec(),
            steer: (self.steer != SteerSensor::None).then_some(self.s.steer_count),
            counts_per_rev: self.spec.counts_per_rev,
            steer_counts_per_rev: self.spec.steer_counts_per_rev,
        });
        OdomState {
            id: id.to_owned(),
            time,
            pose: Pose::from_isometry(&self.s.estimate),
            truth: Pose::from_isometry(truth),
            position_error: e.norm(),
            heading_error: (self.s.estimate.rotation.inverse() * truth.rotation).angle(),
            encoders,
        }
    }
}
