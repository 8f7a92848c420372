//! Differential drive with wheel-torque dynamics, lecture 2.2.1 (Lagrange model after
//! Velagić, Lačević and Peruničić 2005).
//!
//! Equations of motion (lecture, "Dinamička jednadžba mobilnog robota"):
//! A·θ̈_R + B·θ̈_L = τ_R − K_tr·θ̇_R,  B·θ̈_R + A·θ̈_L = τ_L − K_tr·θ̇_L, with
//! A = m r²/4 + r² I₁/D² + I₀, B = m r²/4 − r² I₁/D², I₁ = I_A + m d², I_A = I_C + m d²
//! (the lecture's kinetic-energy expression; its 8R² typo read as 2D², see NOTES.md).
//!
//! Decoupled with s = θ̇_R + θ̇_L and δ = θ̇_R − θ̇_L:
//! (A+B)·ṡ = τ_R + τ_L − K_tr·s,  (A−B)·δ̇ = τ_R − τ_L − K_tr·δ — linear, so for torques
//! held over a step the wheel rates are integrated *exactly* (exponentials, steady state
//! (τ_R ± τ_L)/K_tr, time constants (A ± B)/K_tr), and so are the wheel angles. The pose
//! follows the kinematics v = r·s/2, ω = r·δ/D. Its heading θ(t) = θ₀ + (r/D)∫δ is exact
//! too, but x, y = ∫v cos θ, ∫v sin θ have no simple closed form: they are integrated by
//! 3-point Gauss–Legendre quadrature over the step with the exact v(t) and θ(t) (order 6,
//! exact for polynomials of degree 5). Once the wheel rates have settled (a fixed point of
//! their exponential solution), a step is an exact arc.

use super::{Body, Differential, Encoded};
use fleetsim_proto::drive::DiffDynamicsState;
use super::{bounded, check_limit, scale_to_limit, wrong_drive, DriveModel, Ik};
use crate::se2;
use fleetsim_proto::error::{finite, within};
use fleetsim_proto::limits;
use fleetsim_proto::spec::DiffDynamicsParams;
use fleetsim_proto::{Command, DriveKind, DriveSpec, DriveState, ErrorCode, ProtoError, Twist};
use nalgebra::Isometry2;

use crate::se2::GAUSS_LEGENDRE_3;

model_newtype!(
    /// The torque-driven differential drive's equations over its parameters.
    DiffDynamics(DiffDynamicsParams)
);

/// Wheel torques τ_L, τ_R (N·m).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Torques {
    pub left: f64,
    pub right: f64,
}

/// Wheel rates θ̇_L, θ̇_R (rad/s) and accumulated wheel angles (rad), left then right.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct State {
    pub wheel_rates: [f64; 2],
    pub wheel_angles: [f64; 2],
}

/// One decoupled mode M·ẋ = u − K·x: x(t) and ∫₀ᵗ x for constant u, exactly.
#[derive(Debug, Clone, Copy)]
struct Mode {
    /// K/M (1/s).
    a: f64,
    /// M/K (s).
    inv_a: f64,
    /// u/M.
    b: f64,
}

impl Mode {

    /// Whether x₀ is the steady state b/a to within 1e-13 (relative, or absolute near
    /// zero): the exponential has settled, and freezing it changes nothing measurable.
    fn settled(&self, x0: f64) -> bool {
        if self.a == 0.0 {
            return self.b == 0.0;
        }
        let steady = self.b * self.inv_a;
        (x0 - steady).abs() <= 1e-13 * (1.0 + steady.abs())
    }

    /// g and h (see [`Mode::g_h_from`]) at the quadrature nodes c₁·dt, dt/2, c₃·dt and at dt,
    /// and e^(−a·dt), from three `exp_m1`: c₃ = 1 − c₁, so e^(−a c₃ dt) − 1 =
    /// (E(dt) − E(c₁ dt))/(1 + E(c₁ dt)) with E(t) = e^(−at) − 1, without cancellation.
    fn nodes(&self, dt: f64) -> Nodes {
        let e = |t: f64| (-self.a * t).exp_m1();
        let t = [
            GAUSS_LEGENDRE_3[0].0 * dt,
            GAUSS_LEGENDRE_3[1].0 * dt,
            GAUSS_LEGENDRE_3[2].0 * dt,
            dt,
        ];
        let (e1, eh, ef) = (e(t[0]), e(t[1]), e(dt));
        let ex = [e1, eh, (ef - e1) / (1.0 + e1), ef];
        let mut g = [0.0; 4];
        let mut h = [0.0; 4];
        for k in 0..4 {
            (g[k], h[k]) = self.g_h_from(t[k], ex[k]);
        }
        Nodes { g, h, decay: 1.0 + ef }
    }

    /// g(t) = (1 − e^(−at))/a and h(t) = ∫₀ᵗ g = (t − g)/a, without cancellation, given
    /// E = e^(−at) − 1.
    fn g_h_from(&self, t: f64, e: f64) -> (f64, f64) {
        let at = self.a * t;
        let g = -e / self.a;
        let h = if at < 1e-2 {
            // t²/2 − a t³/6 + a² t⁴/24 − a³ t⁵/120
            t * t * (0.5 - at / 6.0 * (1.0 - at / 4.0 * (1.0 - at / 5.0)))
        } else {
            (t - g) / self.a
        };
        (g, h)
    }

    /// (x(t), ∫₀ᵗ x) at node k of `n`: x = x₀ + (b − a x₀)·g, ∫ = x₀ g + b h.
    fn at(&self, n: &Nodes, k: usize, x0: f64) -> (f64, f64) {
        let (g, h) = (n.g[k], n.h[k]);
        (x0 + (self.b - self.a * x0) * g, x0 * g + self.b * h)
    }

    /// (x(dt), ∫₀ᵈᵗ x) = (x₀ e^(−a dt) + b g, x₀ g + b h).
    fn advance(&self, n: &Nodes, x0: f64) -> (f64, f64) {
        let (g, h) = (n.g[3], n.h[3]);
        (x0 * n.decay + self.b * g, x0 * g + self.b * h)
    }
}

/// A mode's g and h at the three quadrature nodes and at the step's end (index 3), and
/// e^(−a·dt): functions of its rate a and dt alone.
#[derive(Debug, Clone, Copy, Default)]
pub struct Nodes {
    g: [f64; 4],
    h: [f64; 4],
    decay: f64,
}

impl DiffDynamics {
    /// I₁ = I_A + m d² with I_A = I_C + m d² (lecture's energy expression).
    pub fn i1(&self) -> f64 {
        let md2 = self.mass * self.com_offset * self.com_offset;
        self.inertia + md2 + md2
    }

    /// The lecture's inertia coefficients (A, B).
    pub fn a_b(&self) -> (f64, f64) {
        let r2 = self.wheel_radius * self.wheel_radius;
        let d2 = self.wheel_separation * self.wheel_separation;
        let mr = self.mass * r2 / 4.0;
        let rot = r2 * self.i1() / d2;
        (mr + rot + self.wheel_inertia, mr - rot)
    }

    /// Time constants ((A+B)/K_tr, (A−B)/K_tr) of s = θ̇_R + θ̇_L and δ = θ̇_R − θ̇_L.
    pub fn time_constants(&self) -> (f64, f64) {
        let (a, b) = self.a_b();
        ((a + b) / self.friction, (a - b) / self.friction)
    }

    /// Steady wheel rates (θ̇_L, θ̇_R) = (τ_L/K_tr, τ_R/K_tr) under constant torques.
    pub fn steady_rates(&self, t: &Torques) -> [f64; 2] {
        [t.left / self.friction, t.right / self.friction]
    }

    /// Kinematics of the rates: v = r(θ̇_R + θ̇_L)/2, ω = r(θ̇_R − θ̇_L)/D.
    pub fn body_twist(&self, rates: [f64; 2]) -> Twist {
        let r = self.wheel_radius;
        Twist::new(
            r * (rates[1] + rates[0]) / 2.0,
            0.0,
            r * (rates[1] - rates[0]) / self.wheel_separation,
        )
    }

    /// The constants of both modes, from the parameters alone (every division of a step).
    fn rates(&self) -> Rates {
        let (a, b) = self.a_b();
        let m = [a + b, a - b];
        Rates {
            a: m.map(|m| self.friction / m),
            inv_a: m.map(|m| m / self.friction),
            inv_m: m.map(|m| 1.0 / m),
            rad_per_sep: self.wheel_radius / self.wheel_separation,
        }
    }

    /// The modes s = θ̇_R + θ̇_L (M = A + B) and δ = θ̇_R − θ̇_L (M = A − B) under torques.
    fn modes(r: &Rates, t: &Torques) -> (Mode, Mode) {
        (
            Mode {
                a: r.a[0],
                inv_a: r.inv_a[0],
                b: (t.right + t.left) * r.inv_m[0],
            },
            Mode {
                a: r.a[1],
                inv_a: r.inv_a[1],
                b: (t.right - t.left) * r.inv_m[1],
            },
        )
    }

    /// [`DriveModel::steady`] given the [`Rates`].
    fn steady_with(r: &Rates, s: &State, tq: &Torques) -> bool {
        let (ms, md) = Self::modes(r, tq);
        let [l, r] = s.wheel_rates;
        ms.settled(r + l) && md.settled(r - l)
    }
}

/// Both modes' K/M, M/K and 1/M (index 0: s, 1: δ), and r/D.
#[derive(Debug, Clone, Copy, Default)]
pub struct Rates {
    a: [f64; 2],
    inv_a: [f64; 2],
    inv_m: [f64; 2],
    rad_per_sep: f64,
}

/// What steps of one dt need of the parameters alone: the modes' constants and the
/// exponentials at the quadrature nodes.
#[derive(Debug, Clone, Copy, Default)]
pub struct Prepared {
    rates: Rates,
    nodes: [Nodes; 2],
}

impl DriveModel for DiffDynamics {
    type Input = Torques;
    type State = State;
    const KIND: DriveKind = DriveKind::DiffDynamics;

    fn validate(&self) -> Result<(), ProtoError> {
        bounded("wheel_separation", self.wheel_separation, limits::LENGTH)?;
        bounded("wheel_radius", self.wheel_radius, limits::LENGTH)?;
        bounded("mass", self.mass, limits::MASS)?;
        within("com_offset", self.com_offset, limits::LENGTH.1)?;
        bounded("inertia", self.inertia, limits::INERTIA)?;
        bounded("wheel_inertia", self.wheel_inertia, limits::INERTIA)?;
        bounded("friction", self.friction, limits::FRICTION)?;
        bounded("max_torque", self.max_torque, limits::TORQUE)?;
        let (a, b) = self.a_b();
        finite("A (from the inertia parameters)", a)?;
        finite("B (from the inertia parameters)", b)?;
        if a - b < limits::MIN_WHEEL_INERTIA_TERM {
            return Err(ProtoError::new(
                ErrorCode::OutOfRange,
                "A − B = 2r²I₁/D² + I₀ must be ≥ 1e-9 kg·m²: give `inertia` or `wheel_inertia` a positive value",
            ));
        }
        Ok(())
    }

    fn native(&self, _: &State, cmd: &Command) -> Result<Torques, ProtoError> {
        match *cmd {
            Command::Torques { left, right } => {
                check_limit("torques", &[left, right], self.max_torque)?;
                Ok(Torques { left, right })
            }
            _ => Err(wrong_drive(Self::KIND, cmd)),
        }
    }

    /// A contact stops the wheels: their rates go to 0 at once (the lecture's model has
    /// no wall; an impact is outside it), their angles hold.
    fn halted(&self, s: &State) -> State {
        State {
            wheel_rates: [0.0, 0.0],
            wheel_angles: s.wheel_angles,
        }
    }

    fn forward(&self, s: &State, _: &Torques) -> Twist {
        self.body_twist(s.wheel_rates)
    }

    /// Steady-state inverse: the torques τ = K_tr·θ̇* that hold the wheel rates θ̇* of the
    /// wanted (v, ω) (differential-drive inverse kinematics), scaled into `max_torque`.
    /// The robot reaches the twist with the time constants (A ± B)/K_tr.
    fn inverse(&self, _: &State, t: Twist) -> Ik<Torques> {
        let half = t.omega * self.wheel_separation / 2.0;
        let want = [
            self.friction * (t.vx - half) / self.wheel_radius,
            self.friction * (t.vx + half) / self.wheel_radius,
        ];
        let [left, right] = scale_to_limit(want, self.max_torque);
        let tq = Torques { left, right };
        Ik::new(tq, t, self.body_twist(self.steady_rates(&tq)))
    }

    fn step(&self, pose: &mut Isometry2<f64>, s: &mut State, tq: &Torques, dt: f64) {
        self.step_prepared(&self.prepare(dt), pose, s, tq, dt);
    }

    /// The modes' constants and both modes' [`Nodes`] for steps of `dt`: the divisions
    /// and the six `exp_m1` of a step, which depend on the parameters and dt only.
    type Prepared = Prepared;

    fn prepare(&self, dt: f64) -> Prepared {
        let rates = self.rates();
        let (ms, md) = Self::modes(&rates, &Torques::default());
        Prepared {
            rates,
            nodes: [ms.nodes(dt), md.nodes(dt)],
        }
    }

    #[inline(always)]
    fn step_prepared(
        &self,
        prep: &Prepared,
        pose: &mut Isometry2<f64>,
        s: &mut State,
        tq: &Torques,
        dt: f64,
    ) {
        if Self::steady_with(&prep.rates, s, tq) {
            // Settled: constant wheel rates, an exact arc (see `steady`).
            se2::compose(pose, &se2::exp(self.body_twist(s.wheel_rates), dt));
            self.roll_steady(s, tq, dt);
            return;
        }
        self.step_moving_prepared(prep, pose, s, tq, dt);
    }

    /// The step while the wheel rates still change (the modes' exact exponentials, the
    /// pose by quadrature).
    #[inline(always)]
    fn step_moving_prepared(
        &self,
        prep: &Prepared,
        pose: &mut Isometry2<f64>,
        s: &mut State,
        tq: &Torques,
        dt: f64,
    ) {
        let [ns, nd] = &prep.nodes;
        let (ms, md) = Self::modes(&prep.rates, tq);
        let [l, r] = s.wheel_rates;
        let (s0, d0) = (r + l, r - l);
        let (rad, turn_per) = (self.wheel_radius, prep.rates.rad_per_sep);
        let (s1, s_int) = ms.advance(ns, s0);
        let (d1, d_int) = md.advance(nd, d0);
        // x = ∫ v cos θ, y = ∫ v sin θ in the step's start frame, v = r·s(t)/2 and
        // θ(t) = (r/D)·∫δ exact, by Gauss–Legendre quadrature: the heading at the three
        // nodes and at the step's end in four lanes.
        let mut turned = [0.0; 4];
        for (k, t) in turned.iter_mut().take(3).enumerate() {
            *t = turn_per * md.at(nd, k, d0).1;
        }
        turned[3] = turn_per * d_int;
        let (sn, c) = se2::sin_cos_lanes(turned);
        let (mut x, mut y) = (0.0, 0.0);
        for (k, (_, weight)) in GAUSS_LEGENDRE_3.into_iter().enumerate() {
            let (st, _) = ms.at(ns, k, s0);
            let v = rad * st * 0.5;
            x += weight * v * c[k];
            y += weight * v * sn[k];
        }
        let delta = Isometry2::from_parts(
            nalgebra::Translation2::new(x * dt, y * dt),
            nalgebra::UnitComplex::from_cos_sin_unchecked(c[3], sn[3]),
        );
        se2::compose(pose, &delta);
        s.wheel_rates = [(s1 - d1) / 2.0, (s1 + d1) / 2.0];
        s.wheel_angles[0] += (s_int - d_int) / 2.0;
        s.wheel_angles[1] += (s_int + d_int) / 2.0;
    }

    /// Steady once both wheel-rate modes have settled to s∞ = (τ_R + τ_L)/K_tr,
    /// δ∞ = (τ_R − τ_L)/K_tr (to 1e-13); the rates then hold and the pose follows an
    /// exact arc.
    fn steady(&self, s: &State, tq: &Torques, _dt: f64) -> bool {
        Self::steady_with(&self.rates(), s, tq)
    }

    fn steady_prepared(&self, prep: &Prepared, s: &State, tq: &Torques, _dt: f64) -> bool {
        Self::steady_with(&prep.rates, s, tq)
    }

    fn roll_steady(&self, s: &mut State, _: &Torques, t: f64) {
        for (a, w) in s.wheel_angles.iter_mut().zip(s.wheel_rates) {
            *a += w * t;
        }
    }

    fn command(&self, _: &State, t: &Torques) -> Command {
        Command::Torques {
            left: t.left,
            right: t.right,
        }
    }

    fn report(&self, s: &State, tq: &Torques) -> DriveState {
        DriveState::DiffDynamics(DiffDynamicsState {
            wheel_rates: s.wheel_rates,
            wheel_angles: s.wheel_angles,
            torques: [tq.left, tq.right],
        })
    }

    fn encoder_radius(&self) -> f64 {
        self.wheel_radius
    }

    /// Lecture 2.2.1, v_R,L = v ± ωD/2: the kinematics of its two wheels.
    fn encoder_travel(&self, xi: Twist) -> Encoded {
        Differential::axle(self.wheel_separation, self.wheel_radius).encoder_travel(xi)
    }

    /// Lecture 2.2.1, v = (v_R + v_L)/2, ω = (v_R − v_L)/D.
    fn reckon(&self, d: &Encoded, steer: f64) -> Twist {
        Differential::axle(self.wheel_separation, self.wheel_radius).reckon(d, steer)
    }

    /// Steady-state torques for a gentle arc, through the dynamics' time constants.
    fn demo(&self, _t: f64) -> Command {
        Command::twist(Twist::new(0.3, 0.0, 0.4))
    }

    fn body(&self, drive: &DriveState) -> Body {
        Differential::axle(self.wheel_separation, self.wheel_radius).body(drive)
    }

    fn spec(&self) -> DriveSpec {
        DriveSpec::DiffDynamics(self.0)
    }
}
