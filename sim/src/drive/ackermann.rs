//! Ackermann (car-like) drive, lecture 2.2.4: configuration q = (x, y, θ, α), α the
//! virtual central steering angle, |α| ≤ α_max; d the wheelbase, D the track; reference
//! point at the rear axle midpoint.
//!
//! Kinematics (lecture 2.2.4, from the Pfaffian constraints): ẋ = v cos α cos θ,
//! ẏ = v cos α sin θ, θ̇ = (v/d) sin α, α̇ = ω, with v the front wheels' speed (u₁) and ω
//! the steering rate (u₂). Users may instead give a steering-angle set-point, tracked at
//! `max_steer_rate`.
//!
//! Integration of one step: while α moves (at a constant rate, so α(t) = α₀ + α̇t is
//! exact), the heading θ(t) = (v/d)∫sin α and the rear axle's path ∫v cos α have closed
//! forms, and the position ∫v cos α·(cos θ, sin θ) — a Fresnel-type integral with none —
//! is taken by 3-point Gauss–Legendre quadrature on the exact integrand
//! ([`Ackermann::steering`]); from the moment α reaches its set-point or limit it is
//! constant and the rest of the step is an exact arc ([`se2::exp`]).
//!
//! Front wheel angles (the corrected Ackermann equation, see NOTES.md):
//! cot α_outer − cot α_inner = D/d and cot α = cot α_inner + D/(2d); the inner wheel turns
//! more. In tangent form, for either sign of α: tan α_L = 2d·tan α/(2d − D·tan α),
//! tan α_R = 2d·tan α/(2d + D·tan α).

use super::{body, Body, Differential, Encoded, SteerSensor, WheelAt};
use fleetsim_proto::drive::AckermannState;
use super::tricycle::{steered_inverse, steered_twist};
use super::{bounded, wrong_drive, DriveModel, Ik};
use crate::se2;
use fleetsim_proto::error::{positive, within};
use fleetsim_proto::limits;
use fleetsim_proto::spec::AckermannParams;
use fleetsim_proto::{Command, DriveKind, DriveSpec, DriveState, ErrorCode, ProtoError, Twist};
use nalgebra::Isometry2;
use std::f64::consts::FRAC_PI_2;

/// The most the heading or the steering angle turns within one quadrature panel of the
/// moving phase (rad): a step of 10 ms takes one panel; longer steps or faster turns take
/// more ([`Ackermann::steering`]).
const PANEL_TURN: f64 = 0.25;

model_newtype!(
    /// The Ackermann drive's equations over its parameters.
    Ackermann(AckermannParams)
);

/// How the steering angle is driven.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Steer {
    /// Track this α at `max_steer_rate`.
    Target(f64),
    /// α̇ (the lecture's u₂), until α reaches ±α_max.
    Rate(f64),
}

/// Front-wheel speed v (m/s) and the steering input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Input {
    pub v: f64,
    pub steer: Steer,
}

impl Default for Input {
    fn default() -> Self {
        Input {
            v: 0.0,
            steer: Steer::Target(0.0),
        }
    }
}

/// What steps of one dt need of the parameters alone: the steering's closed-form lanes
/// at the quadrature nodes for a turn at `max_steer_rate` throughout the step (a
/// set-point the steering has not reached), see [`Ackermann::prepare`].
#[derive(Debug, Clone, Copy, Default)]
pub struct Prepared {
    table: Option<NodeTable>,
}

/// [`Ackermann::steering`]'s (sin φ, cos φ, sin φ/φ, (1 − cos φ)/φ) at the nodes and
/// end of a one-panel step of `dt` turning at `rate`.
#[derive(Debug, Clone, Copy)]
struct NodeTable {
    dt: f64,
    rate: f64,
    lanes: [[f64; 4]; 4],
}

/// The steering angle α and the rear wheels' rotations (rad), left then right.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct State {
    pub steer: f64,
    pub wheel_angles: [f64; 2],
}

impl Ackermann {
    /// Front wheel angles (α_L, α_R) for the central angle α.
    pub fn wheel_steer(&self, steer: f64) -> [f64; 2] {
        let (d2, tr) = (2.0 * self.wheelbase, self.track);
        let t = steer.tan();
        [
            (d2 * t / (d2 - tr * t)).atan(),
            (d2 * t / (d2 + tr * t)).atan(),
        ]
    }

    /// Signed turning radius of the rear axle midpoint, R = d·cot α.
    pub fn turning_radius(&self, steer: f64) -> f64 {
        self.wheelbase * (FRAC_PI_2 - steer).tan()
    }

    /// The set-point α is heading to under this input.
    pub fn steer_target(&self, s: &State, i: &Input) -> f64 {
        match i.steer {
            Steer::Target(a) => a,
            Steer::Rate(u) if u > 0.0 => self.max_steer_angle,
            Steer::Rate(u) if u < 0.0 => -self.max_steer_angle,
            Steer::Rate(_) => s.steer,
        }
    }
}

impl Ackermann {
    /// The moving phase of lecture 2.2.4's kinematics, ẋ = v cos α cos θ,
    /// ẏ = v cos α sin θ, θ̇ = (v/d) sin α, α̇ = rate, over `t1` seconds from α₀ in the
    /// body frame at its start: the body-frame displacement, the rear axle's path and
    /// the heading turned.
    ///
    /// With φ = rate·t, S = sin φ/φ and C = (1 − cos φ)/φ (continuous through rate = 0):
    /// θ(t) = (v t/d)(sin α₀·S + cos α₀·C) and path(t) = v t (cos α₀·S − sin α₀·C),
    /// exactly; x and y are ∫v cos α(t)·(cos θ(t), sin θ(t)) dt by 3-point Gauss–Legendre
    /// on panels over which θ and α each turn by at most [`PANEL_TURN`] (an error of order
    /// h⁷ per panel: below 1e-15 m for a 10 ms step at 2 m/s on full lock).
    pub fn steering(v: f64, d: f64, a0: f64, rate: f64, t1: f64) -> (Isometry2<f64>, f64, f64) {
        Self::steering_with(v, d, a0, rate, t1, None)
    }

    /// The lanes of φ = rate·t at a single panel's nodes and end, (sin φ, cos φ, sin φ/φ,
    /// (1 − cos φ)/φ), for steps of `dt` turning the steering at `rate` throughout:
    /// `None` unless rate·dt is within the series' range, where a turn the other way
    /// has the same values with sin φ and (1 − cos φ)/φ negated, bit for bit (odd and
    /// even series).
    fn node_table(rate: f64, dt: f64) -> Option<NodeTable> {
        if !(rate > 0.0 && dt > 0.0 && rate * dt < 0.25) {
            return None;
        }
        let [(c0, _), (c1, _), (c2, _)] = se2::GAUSS_LEGENDRE_3;
        let t = [c0 * dt, c1 * dt, c2 * dt, dt];
        Some(NodeTable {
            dt,
            rate,
            lanes: se2::sin_cos_ratios_lanes(t.map(|t| rate * t)),
        })
    }

    /// [`Ackermann::steering`], with the nodes' lanes from `table` when it holds them
    /// for this step (one panel over the whole step at ±its rate): the same bits.
    #[inline(always)]
    fn steering_with(
        v: f64,
        d: f64,
        a0: f64,
        rate: f64,
        t1: f64,
        table: Option<&NodeTable>,
    ) -> (Isometry2<f64>, f64, f64) {
        let (sa, ca) = se2::sin_cos(a0);
        let v_per_d = v / d;
        let [(n0, _), (n1, _), (n2, _)] = se2::GAUSS_LEGENDRE_3;
        // One panel for the steps of a simulation; a bound keeps a hostile step finite
        // in time.
        let turn = (rate.abs() + v_per_d.abs()) * t1;
        if turn <= PANEL_TURN {
            // The step of a commanded fleet: one panel whose lanes the class prepared
            // (the same bits as computing them).
            if let Some(tb) = table.filter(|tb| t1 == tb.dt && rate.abs() == tb.rate) {
                let [sp, cp, s1, c1] = tb.lanes;
                let lanes = if rate > 0.0 {
                    [sp, cp, s1, c1]
                } else {
                    [sp.map(|x| -x), cp, s1, c1.map(|x| -x)]
                };
                let t = [n0 * t1, n1 * t1, n2 * t1, t1];
                let (x, y, end) = Self::panel((v, v_per_d), (sa, ca), t, lanes, (0.0, 0.0));
                return Self::moved(x * t1, y * t1, end);
            }
        }
        let panels = if turn <= PANEL_TURN {
            1.0
        } else {
            (turn / PANEL_TURN).ceil().min(1024.0)
        };
        let h = t1 / panels;
        let (mut x, mut y) = (0.0, 0.0);
        let mut end = [0.0; 4];
        for p in 0..panels as u32 {
            let t0 = f64::from(p) * h;
            let t = [t0 + n0 * h, t0 + n1 * h, t0 + n2 * h, t1];
            let lanes = se2::sin_cos_ratios_lanes(t.map(|t| rate * t));
            (x, y, end) = Self::panel((v, v_per_d), (sa, ca), t, lanes, (x, y));
        }
        Self::moved(x * h, y * h, end)
    }

    /// One panel of [`Ackermann::steering`] in four lanes: its three nodes and the
    /// step's end, at times `t`, with `lanes` the (sin φ, cos φ, sin φ/φ, (1 − cos φ)/φ)
    /// of φ = rate·t there and (sin α₀, cos α₀). At each, in closed form,
    /// cos α(t) = cos(α₀ + φ), θ(t) and path(t); then sin and cos of θ: the weighted
    /// sums of v cos α·(cos θ, sin θ) (before the factor h) added to `(x, y)`, and
    /// (θ, path, sin θ, cos θ) at the end.
    #[inline(always)]
    fn panel(
        (v, v_per_d): (f64, f64),
        (sa, ca): (f64, f64),
        t: [f64; 4],
        [sp, cp, s1, c1]: [[f64; 4]; 4],
        (mut x, mut y): (f64, f64),
    ) -> (f64, f64, [f64; 4]) {
        let [(_, w0), (_, w1), (_, w2)] = se2::GAUSS_LEGENDRE_3;
        let mut cos_a = [0.0; 4];
        let mut theta = [0.0; 4];
        for k in 0..4 {
            cos_a[k] = ca * cp[k] - sa * sp[k];
            theta[k] = v_per_d * t[k] * (sa * s1[k] + ca * c1[k]);
        }
        let path = v * t[3] * (ca * s1[3] - sa * c1[3]);
        let (st, ct) = se2::sin_cos_lanes(theta);
        for (k, w) in [w0, w1, w2].into_iter().enumerate() {
            let u = w * v * cos_a[k];
            x += u * ct[k];
            y += u * st[k];
        }
        (x, y, [theta[3], path, st[3], ct[3]])
    }

    /// The moving phase's result from the weighted sums (times h) and the end lanes.
    #[inline(always)]
    fn moved(x: f64, y: f64, [theta, path, st, ct]: [f64; 4]) -> (Isometry2<f64>, f64, f64) {
        (
            Isometry2::from_parts(
                nalgebra::Translation2::new(x, y),
                nalgebra::UnitComplex::from_cos_sin_unchecked(ct, st),
            ),
            path,
            theta,
        )
    }
}

impl DriveModel for Ackermann {
    type Input = Input;
    type State = State;
    const KIND: DriveKind = DriveKind::Ackermann;

    /// The nodes' lanes of a step that turns the steering at `max_steer_rate`
    /// throughout (they depend on the rate and dt only).
    type Prepared = Prepared;

    fn prepare(&self, dt: f64) -> Prepared {
        Prepared {
            table: Self::node_table(self.max_steer_rate, dt),
        }
    }

    fn validate(&self) -> Result<(), ProtoError> {
        bounded("wheelbase", self.wheelbase, limits::LENGTH)?;
        bounded("track", self.track, limits::LENGTH)?;
        bounded("wheel_radius", self.wheel_radius, limits::LENGTH)?;
        bounded("max_speed", self.max_speed, limits::SPEED)?;
        positive("max_steer_angle", self.max_steer_angle)?;
        bounded("max_steer_rate", self.max_steer_rate, limits::ANGULAR_RATE)?;
        if self.max_steer_angle >= FRAC_PI_2
            || self.max_steer_angle.tan() >= 2.0 * self.wheelbase / self.track
        {
            return Err(ProtoError::new(
                ErrorCode::OutOfRange,
                format!(
                    "`max_steer_angle` = {} turns the inner wheel past 90°: need tan α_max < 2d/D = {}",
                    self.max_steer_angle,
                    2.0 * self.wheelbase / self.track
                ),
            ));
        }
        Ok(())
    }

    fn native(&self, _: &State, cmd: &Command) -> Result<Input, ProtoError> {
        match *cmd {
            Command::Ackermann { v, steer } => {
                within("v", v, self.max_speed)?;
                within("steer", steer, self.max_steer_angle)?;
                Ok(Input {
                    v,
                    steer: Steer::Target(steer),
                })
            }
            Command::AckermannRate { v, steer_rate } => {
                within("v", v, self.max_speed)?;
                within("steer_rate", steer_rate, self.max_steer_rate)?;
                Ok(Input {
                    v,
                    steer: Steer::Rate(steer_rate),
                })
            }
            _ => Err(wrong_drive(Self::KIND, cmd)),
        }
    }

    fn stop(&self, s: &State, _: &Input) -> Input {
        Input {
            v: 0.0,
            steer: Steer::Target(s.steer),
        }
    }

    fn forward(&self, s: &State, i: &Input) -> Twist {
        steered_twist(self.wheelbase, i.v, s.steer)
    }

    /// The tricycle's steered inverse with α_max; the set-point is reached at
    /// `max_steer_rate`, so `achieved` is the twist once steering has settled.
    fn inverse(&self, s: &State, t: Twist) -> Ik<Input> {
        let (v, steer) = steered_inverse(
            self.wheelbase,
            self.max_steer_angle,
            self.max_speed,
            s.steer,
            t,
        );
        let i = Input {
            v,
            steer: Steer::Target(steer),
        };
        Ik::new(i, t, steered_twist(self.wheelbase, v, steer))
    }

    fn step(&self, pose: &mut Isometry2<f64>, s: &mut State, i: &Input, dt: f64) {
        self.step_prepared(&self.prepare(dt), pose, s, i, dt);
    }

    #[inline(always)]
    fn step_prepared(
        &self,
        prep: &Prepared,
        pose: &mut Isometry2<f64>,
        s: &mut State,
        i: &Input,
        dt: f64,
    ) {
        let a0 = s.steer;
        let target = self.steer_target(s, i);
        let rate = match i.steer {
            Steer::Target(_) => self.max_steer_rate.copysign(target - a0),
            Steer::Rate(u) => u,
        };
        let t_move = if target == a0 || rate == 0.0 {
            0.0
        } else {
            ((target - a0) / rate).max(0.0)
        };
        let (d, v) = (self.wheelbase, i.v);
        let mut path = 0.0;
        let mut turn = 0.0;
        let t1 = t_move.min(dt);
        if t1 > 0.0 {
            let (delta, dist, turned) =
                Self::steering_with(v, d, a0, rate, t1, prep.table.as_ref());
            se2::compose(pose, &delta);
            path += dist;
            turn += turned;
            s.steer = if t1 == t_move { target } else { a0 + rate * t1 };
        }
        let t2 = dt - t1;
        if t2 > 0.0 {
            let tw = steered_twist(d, v, s.steer);
            se2::compose(pose, &se2::exp(tw, t2));
            path += tw.vx * t2;
            turn += tw.omega * t2;
        }
        let half = self.track / 2.0 * turn;
        s.wheel_angles[0] += (path - half) / self.wheel_radius;
        s.wheel_angles[1] += (path + half) / self.wheel_radius;
    }

    /// Every number of the state and inputs, without the trigonometry of `forward`.
    fn finite(&self, s: &State, i: &Input) -> bool {
        let (Steer::Target(u) | Steer::Rate(u)) = i.steer;
        (s.steer + s.wheel_angles[0] + s.wheel_angles[1] + i.v + u).is_finite()
    }

    /// Steady once α has reached the set-point (or the limit its rate drives it to).
    fn steady(&self, s: &State, i: &Input, _dt: f64) -> bool {
        self.steer_target(s, i) == s.steer
    }

    fn roll_steady(&self, s: &mut State, i: &Input, t: f64) {
        let tw = steered_twist(self.wheelbase, i.v, s.steer);
        let half = self.track / 2.0 * (tw.omega * t);
        let path = tw.vx * t;
        s.wheel_angles[0] += (path - half) / self.wheel_radius;
        s.wheel_angles[1] += (path + half) / self.wheel_radius;
    }

    fn command(&self, _: &State, i: &Input) -> Command {
        match i.steer {
            Steer::Target(steer) => Command::Ackermann { v: i.v, steer },
            Steer::Rate(steer_rate) => Command::AckermannRate { v: i.v, steer_rate },
        }
    }

    /// The smallest turning radius, d·cot α_max.
    fn min_turning_radius(&self) -> f64 {
        self.turning_radius(self.max_steer_angle)
    }

    fn report(&self, s: &State, i: &Input) -> DriveState {
        DriveState::Ackermann(AckermannState {
            speed: i.v,
            steer: s.steer,
            steer_target: self.steer_target(s, i),
            wheel_steer: self.wheel_steer(s.steer),
            wheel_angles: s.wheel_angles,
        })
    }

    const STEER_SENSOR: SteerSensor = SteerSensor::Absolute;

    fn encoder_radius(&self) -> f64 {
        self.wheel_radius
    }

    /// Lecture 2.2.1's axle equations on the passive rear axle of track D.
    fn encoder_travel(&self, xi: Twist) -> Encoded {
        Differential::axle(self.track, self.wheel_radius).encoder_travel(xi)
    }

    fn reckon(&self, d: &Encoded, steer: f64) -> Twist {
        Differential::axle(self.track, self.wheel_radius).reckon(d, steer)
    }

    fn steer_angle(&self, state: &State, _input: &Input) -> f64 {
        state.steer
    }

    /// A slalom, the steering set-point tracked at the rate limit.
    fn demo(&self, t: f64) -> Command {
        Command::Ackermann {
            v: 0.6,
            steer: 0.5 * (0.5 * t).sin(),
        }
    }

    fn body(&self, drive: &DriveState) -> Body {
        let (d, t, r) = (self.wheelbase, self.track, self.wheel_radius);
        let [left, right] = match drive {
            DriveState::Ackermann(s) => s.wheel_steer,
            _ => [0.0; 2],
        };
        let mut wheels = body::axle(t, r);
        wheels.push(WheelAt::new(d, t / 2.0, r, left));
        wheels.push(WheelAt::new(d, -t / 2.0, r, right));
        Body {
            outline: body::rect(0.6 * d, 0.6 * t, 0.5 * d),
            wheels,
            length: 1.1 * d,
        }
    }

    fn spec(&self) -> DriveSpec {
        DriveSpec::Ackermann(self.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_prepared_node_table_gives_the_same_bits_either_way_round() {
        let dt = 0.01;
        let rate = 1.3;
        let table = Ackermann::node_table(rate, dt).expect("within the series' range");
        let bits = |r: &(Isometry2<f64>, f64, f64)| {
            let (p, path, theta) = r;
            [
                p.translation.x,
                p.translation.y,
                p.rotation.re,
                p.rotation.im,
                *path,
                *theta,
            ]
            .map(f64::to_bits)
        };
        for v in [0.0, 0.4, -1.7, 2.0] {
            for a0 in [0.0, 0.2, -0.5, 0.61] {
                for r in [rate, -rate] {
                    let plain = Ackermann::steering(v, 0.6, a0, r, dt);
                    let tabled = Ackermann::steering_with(v, 0.6, a0, r, dt, Some(&table));
                    assert_eq!(bits(&plain), bits(&tabled), "v {v} α₀ {a0} rate {r}");
                }
                // Another step length or rate does not take the table's values.
                let short = Ackermann::steering_with(v, 0.6, a0, rate, dt / 2.0, Some(&table));
                assert_eq!(
                    bits(&short),
                    bits(&Ackermann::steering(v, 0.6, a0, rate, dt / 2.0))
                );
            }
        }
        assert!(Ackermann::node_table(30.0, dt).is_none(), "past the series");
        assert!(Ackermann::node_table(0.0, dt).is_none());
    }
}
