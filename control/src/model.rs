//! The nonlinear model (1)–(5) of the self-balancing robot, with the paper's misprints corrected
//! (docs/control.md, "Model (1)–(5)"). θ > 0 is a forward lean; a positive wheel torque drives the robot forward.

use serde::{Deserialize, Serialize};

use crate::params::RobotParams;

/// Pitch and yaw torques u = [Cθ, Cδ] of (1), per wheel (τ_right = Cθ + Cδ, τ_left = Cθ − Cδ).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Torques {
    pub c_theta: f64,
    pub c_delta: f64,
}

/// The terms of (1) that depend on the state: F = [f1, f2, 0], G = [g11 0; g21 0; 0 g32].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dynamics {
    pub f1: f64,
    pub f2: f64,
    pub g11: f64,
    pub g21: f64,
    pub g32: f64,
}

impl Dynamics {
    /// ẍ̄2 = F + G·u + D of (1): returns [v̇, θ̈, ω̇].
    pub fn accelerations(&self, u: Torques, d: [f64; 3]) -> [f64; 3] {
        [
            self.f1 + self.g11 * u.c_theta + d[0],
            self.f2 + self.g21 * u.c_theta + d[1],
            self.g32 * u.c_delta + d[2],
        ]
    }

    /// G·u of (1).
    pub fn gu(&self, u: Torques) -> [f64; 3] {
        [
            self.g11 * u.c_theta,
            self.g21 * u.c_theta,
            self.g32 * u.c_delta,
        ]
    }
}

/// The plant's full state: x̄ of (1) plus the world pose of (5).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PlantState {
    /// x: travelled chassis displacement, m.
    pub x: f64,
    /// v = ẋ: forward speed of the chassis, m/s.
    pub v: f64,
    /// θ: pitch, rad (forward lean positive).
    pub theta: f64,
    /// θ̇, rad/s.
    pub theta_dot: f64,
    /// δ: yaw, rad, counter-clockwise seen from above.
    pub delta: f64,
    /// ω = δ̇, rad/s.
    pub omega: f64,
    /// X: world position, m.
    pub px: f64,
    /// Y: world position, m.
    pub py: f64,
}

impl PlantState {
    fn to_array(self) -> [f64; 8] {
        [
            self.x,
            self.v,
            self.theta,
            self.theta_dot,
            self.delta,
            self.omega,
            self.px,
            self.py,
        ]
    }

    fn from_array(a: [f64; 8]) -> Self {
        Self {
            x: a[0],
            v: a[1],
            theta: a[2],
            theta_dot: a[3],
            delta: a[4],
            omega: a[5],
            px: a[6],
            py: a[7],
        }
    }

    /// `self + k·d`, component-wise (for the integrator).
    fn add_scaled(self, d: [f64; 8], k: f64) -> Self {
        let mut a = self.to_array();
        for (ai, di) in a.iter_mut().zip(d) {
            *ai += k * di;
        }
        Self::from_array(a)
    }

    pub fn is_finite(&self) -> bool {
        self.to_array().iter().all(|v| v.is_finite())
    }
}

/// What stands between the torque a wheel is commanded and the torque it puts on the wheel: each
/// drive's torque scale (a motor constant off by a factor, a gear) and viscous friction in the
/// wheel's bearing and gear, on its rate relative to the body. A property of the plant the
/// controller's model leaves out; `identify` estimates it (docs/identification.md).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Drivetrain {
    /// Produced over commanded torque, right and left wheel.
    pub torque_scale: [f64; 2],
    /// b: friction torque per rad/s of the wheel relative to the body, N·m·s/rad.
    pub viscous_nm_s_per_rad: f64,
}

impl Drivetrain {
    /// Every commanded torque reaches its wheel, nothing is lost.
    pub const IDEAL: Drivetrain = Drivetrain {
        torque_scale: [1.0, 1.0],
        viscous_nm_s_per_rad: 0.0,
    };

    pub fn is_ideal(&self) -> bool {
        *self == Self::IDEAL
    }

    /// τ_i = k_i·τ_cmd,i − b·ψ̇_i: the torques on the wheels (right, left) for the commanded
    /// ones and the wheels' rates relative to the body ψ̇ ([`Model::relative_wheel_rates`]).
    pub fn wheel_torques(&self, commanded: [f64; 2], relative_rates: [f64; 2]) -> [f64; 2] {
        [0, 1].map(|i| {
            self.torque_scale[i] * commanded[i] - self.viscous_nm_s_per_rad * relative_rates[i]
        })
    }
}

impl Default for Drivetrain {
    fn default() -> Self {
        Self::IDEAL
    }
}

impl Torques {
    /// The per-wheel torques (right, left): τ_right = Cθ + Cδ, τ_left = Cθ − Cδ.
    pub fn per_wheel(self) -> [f64; 2] {
        [self.c_theta + self.c_delta, self.c_theta - self.c_delta]
    }

    /// The inverse of [`Torques::per_wheel`].
    pub fn from_wheels([right, left]: [f64; 2]) -> Self {
        Self {
            c_theta: 0.5 * (right + left),
            c_delta: 0.5 * (right - left),
        }
    }
}

/// The robot model with its derived constants.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Model {
    pub params: RobotParams,
    /// M = Mp + 2Jr/R² + 2Mr: the mass seen by a forward push.
    pub m_total: f64,
    /// Mp·L² + Jp: pitch inertia of the body about the axle.
    pub i_body: f64,
    /// g32 of (1): constant.
    g32: f64,
    /// +1 for the corrected g21; −1 reproduces the paper's printed sign (tests only).
    g21_sign: f64,
    /// Ideal in the controller's model; a simulated plant may lose torque on the way.
    drivetrain: Drivetrain,
}

impl Model {
    pub fn new(params: RobotParams) -> Self {
        let p = params;
        let m_total = p.mp + 2.0 * p.jr / (p.r * p.r) + 2.0 * p.mr;
        let i_body = p.mp * p.l * p.l + p.jp;
        let g32 =
            2.0 * p.d_bar / ((p.mr * p.r + p.jr / p.r) * p.d_bar * p.d_bar + 2.0 * p.j_delta * p.r);
        Self {
            params,
            m_total,
            i_body,
            g32,
            g21_sign: 1.0,
            drivetrain: Drivetrain::IDEAL,
        }
    }

    /// The plant with `drivetrain` between the torques it is given and its wheels.
    pub fn with_drivetrain(mut self, drivetrain: Drivetrain) -> Self {
        self.drivetrain = drivetrain;
        self
    }

    pub fn drivetrain(&self) -> Drivetrain {
        self.drivetrain
    }

    /// ψ = (x ± δ·D̄/2)/R − θ: each wheel's angle relative to the body (right, left), rad, what
    /// its encoder measures (from the pose of the start, where every angle is zero).
    pub fn relative_wheel_angles(&self, s: &PlantState) -> [f64; 2] {
        let p = &self.params;
        [1.0, -1.0].map(|side| (s.x + side * s.delta * p.d_bar / 2.0) / p.r - s.theta)
    }

    /// ψ̇ = (v ± ω·D̄/2)/R − θ̇: each wheel's rate relative to the body (right, left), rad/s, what
    /// its encoder measures.
    pub fn relative_wheel_rates(&self, s: &PlantState) -> [f64; 2] {
        let p = &self.params;
        [1.0, -1.0].map(|side| (s.v + side * s.omega * p.d_bar / 2.0) / p.r - s.theta_dot)
    }

    /// The model with the sign of g21 as the paper prints it: physically wrong, kept to show
    /// that it fails (`sim/tests/paper_claims.rs` runs it); no controller is built on it.
    pub fn with_printed_g21(mut self) -> Self {
        self.g21_sign = -1.0;
        self
    }

    /// B = Mp²L²cos²θ − (MpL² + Jp)·M of (1); negative for every θ.
    pub fn b(&self, theta: f64) -> f64 {
        let p = &self.params;
        let c = theta.cos();
        p.mp * p.mp * p.l * p.l * c * c - self.i_body * self.m_total
    }

    /// F and G of (1) at (θ, θ̇).
    pub fn dynamics(&self, theta: f64, theta_dot: f64) -> Dynamics {
        let p = &self.params;
        let (s, c) = theta.sin_cos();
        let mpl = p.mp * p.l;
        let b = mpl * mpl * c * c - self.i_body * self.m_total;
        let td2 = theta_dot * theta_dot;
        // Misprint 4 corrected: the centripetal term of f1 carries θ̇², as the Lagrangian gives.
        let f1 = (mpl * mpl * p.g * s * c - self.i_body * mpl * td2 * s) / b;
        let f2 = (mpl * mpl * td2 * s * c - mpl * p.g * s * self.m_total) / b;
        let g11 = -2.0 * (self.i_body + mpl * p.r * c) / (p.r * b);
        // Misprint 1 corrected: g21 = +2(MpL cosθ + M·R)/(R·B) < 0; the paper prints −2(...).
        let g21 = self.g21_sign * 2.0 * (mpl * c + self.m_total * p.r) / (p.r * b);
        Dynamics {
            f1,
            f2,
            g11,
            g21,
            g32: self.g32,
        }
    }

    /// g32 of (1).
    pub fn g32(&self) -> f64 {
        self.g32
    }

    /// a1 = ∂f1/∂θ and a2 = ∂f2/∂θ at θ = θ̇ = 0: the linearised gravity terms.
    pub fn gravity_gradients(&self) -> (f64, f64) {
        let p = &self.params;
        let mpl = p.mp * p.l;
        let b0 = self.b(0.0);
        (mpl * mpl * p.g / b0, -mpl * p.g * self.m_total / b0)
    }

    /// Time derivative of the full state under torques `u` and disturbance `d` ((1) and (5)).
    pub fn derivative(&self, s: &PlantState, u: Torques, d: [f64; 3]) -> [f64; 8] {
        // The ideal drivetrain is skipped, not applied as ×1 − 0: the controller's runs stay
        // bit for bit what they were.
        let u = if self.drivetrain.is_ideal() {
            u
        } else {
            let produced = self
                .drivetrain
                .wheel_torques(u.per_wheel(), self.relative_wheel_rates(s));
            Torques::from_wheels(produced)
        };
        let [v_dot, theta_ddot, omega_dot] =
            self.dynamics(s.theta, s.theta_dot).accelerations(u, d);
        let (sd, cd) = s.delta.sin_cos();
        [
            s.v,
            v_dot,
            s.theta_dot,
            theta_ddot,
            s.omega,
            omega_dot,
            s.v * cd,
            s.v * sd,
        ]
    }

    /// One classical Runge–Kutta step of length `h` with `u` held and `d(t)` evaluated at the
    /// stage times.
    pub fn rk4_step(
        &self,
        s: &PlantState,
        t: f64,
        h: f64,
        u: Torques,
        d: impl Fn(f64) -> [f64; 3],
    ) -> PlantState {
        let d_mid = d(t + 0.5 * h);
        let k1 = self.derivative(s, u, d(t));
        let k2 = self.derivative(&s.add_scaled(k1, 0.5 * h), u, d_mid);
        let k3 = self.derivative(&s.add_scaled(k2, 0.5 * h), u, d_mid);
        let k4 = self.derivative(&s.add_scaled(k3, h), u, d(t + h));
        let mut incr = [0.0; 8];
        for i in 0..8 {
            incr[i] = (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) / 6.0;
        }
        s.add_scaled(incr, h)
    }

    /// Yaw inertia about the vertical axis including the wheels: g32 = D̄ / (R·I_δ).
    pub fn yaw_inertia(&self) -> f64 {
        let p = &self.params;
        p.j_delta + (p.mr + p.jr / (p.r * p.r)) * p.d_bar * p.d_bar / 2.0
    }

    /// Mechanical energy of the pitch–translation and yaw subsystems, J. Conserved when u = 0
    /// and D = 0.
    pub fn energy(&self, s: &PlantState) -> f64 {
        let p = &self.params;
        let mpl = p.mp * p.l;
        let kinetic = 0.5 * self.m_total * s.v * s.v
            + mpl * s.theta.cos() * s.v * s.theta_dot
            + 0.5 * self.i_body * s.theta_dot * s.theta_dot
            + 0.5 * self.yaw_inertia() * s.omega * s.omega;
        kinetic + mpl * p.g * s.theta.cos()
    }
}
