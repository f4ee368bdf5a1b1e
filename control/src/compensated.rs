//! The equilibrium pitch θ* of the compensated surface (docs/compensated-surface.md §2): the lean
//! at which (1), with the wheel torque Cθ as its single input, holds v̇ = a, θ̈ = 0, θ̇ = 0
//! against the disturbances d1, d2.

use crate::model::Model;

/// W(θ) = α sinθ + β cosθ + γ, whose root is θ* (docs §2, eq. (E4)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EquilibriumEquation {
    /// α = Mp·L·g.
    pub alpha: f64,
    /// β = Mp·L·(d1 − a + R·d2).
    pub beta: f64,
    /// γ = M·R·(d1 − a) + (MpL² + Jp)·d2.
    pub gamma: f64,
}

impl EquilibriumEquation {
    /// The equation for disturbances d1, d2 and commanded acceleration a.
    pub fn new(model: &Model, d1: f64, d2: f64, a: f64) -> Self {
        let p = &model.params;
        let mpl = p.mp * p.l;
        Self {
            alpha: mpl * p.g,
            beta: mpl * (d1 - a + p.r * d2),
            gamma: model.m_total * p.r * (d1 - a) + model.i_body * d2,
        }
    }

    /// W(θ); g21(f1 + d1 − a) − g11(f2 + d2) at θ̇ = 0 equals 2·W(θ)/(R·B(θ)) (docs (E3)).
    pub fn w(&self, theta: f64) -> f64 {
        let (s, c) = theta.sin_cos();
        self.alpha * s + self.beta * c + self.gamma
    }
}

/// θ* and how it moves with its inputs.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct EquilibriumPitch {
    /// θ*, rad, within ±bound.
    pub theta_star: f64,
    /// ∂θ*/∂d1, ∂θ*/∂d2 and ∂θ*/∂a (docs (E6)); zero when θ* is held at the bound.
    pub sensitivity: [f64; 3],
    /// True when the equilibrium lies beyond ±bound, or does not exist, and θ* is the bound.
    pub saturated: bool,
}

impl EquilibriumPitch {
    /// dθ*/dt = ∂θ*/∂d1·ḋ1 + ∂θ*/∂d2·ḋ2 + ∂θ*/∂a·ȧ (docs (E6)).
    pub fn rate(&self, d1_dot: f64, d2_dot: f64, a_dot: f64) -> f64 {
        let [s1, s2, sa] = self.sensitivity;
        s1 * d1_dot + s2 * d2_dot + sa * a_dot
    }
}

/// θ* in closed form (docs (E5)): with ρ = √(α² + β²) and φ = atan2(β, α),
/// W(θ) = ρ·sin(θ + φ) + γ, so θ* = −asin(γ/ρ) − φ, the root with W' > 0 nearest upright.
/// Clamped to ±`bound`; allocation-free, a fixed handful of flops.
pub fn equilibrium_pitch(model: &Model, d1: f64, d2: f64, a: f64, bound: f64) -> EquilibriumPitch {
    let eq = EquilibriumEquation::new(model, d1, d2, a);
    let rho = eq.alpha.hypot(eq.beta);
    let phi = eq.beta.atan2(eq.alpha);
    let ratio = eq.gamma / rho;
    if !ratio.is_finite() {
        return EquilibriumPitch {
            saturated: true,
            ..Default::default()
        };
    }
    if ratio.abs() >= 1.0 {
        // No lean holds a disturbance this large: lean as far as allowed against it.
        return EquilibriumPitch {
            theta_star: -bound * ratio.signum(),
            sensitivity: [0.0; 3],
            saturated: true,
        };
    }
    let root = -ratio.asin() - phi;
    if root.abs() > bound {
        return EquilibriumPitch {
            theta_star: root.clamp(-bound, bound),
            sensitivity: [0.0; 3],
            saturated: true,
        };
    }
    // Implicit-function theorem on W(θ*; d1, d2, a) = 0: ∂W/∂d1 = MpL cosθ + MR = −∂W/∂a,
    // ∂W/∂d2 = MpL² + Jp + MpLR cosθ, W'(θ*) = ρ·cos(θ* + φ) > 0.
    let p = &model.params;
    let mpl = p.mp * p.l;
    let c = root.cos();
    let w_d1 = mpl * c + model.m_total * p.r;
    let w_d2 = model.i_body + mpl * p.r * c;
    let w_theta = rho * (root + phi).cos();
    EquilibriumPitch {
        theta_star: root,
        sensitivity: [-w_d1 / w_theta, -w_d2 / w_theta, w_d1 / w_theta],
        saturated: false,
    }
}

/// The lean the compensated surface slides to: θ* through a critically damped second-order
/// filter at ω_f, fed with θ* + (2/ω_f)·θ̇* + θ̈*/ω_f² so that its lag cancels for a θ* whose
/// rates the observer knows (docs/compensated-surface.md §5, (E13)). Its own rates are exact
/// (they are its state), so σ̇ carries no error of differentiated estimates, and a jump of D̂
/// reaches σ smoothly, at most at the filter's pace.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThetaStarFilter {
    omega: f64,
    /// θ_r and θ̇_r.
    state: [f64; 2],
}

impl ThetaStarFilter {
    pub fn new(omega: f64) -> Self {
        Self {
            omega,
            state: [0.0; 2],
        }
    }

    /// Back to θ_r = 0, θ̇_r = 0 (upright, as the observer's D̂ = 0).
    pub fn reset(&mut self) {
        self.state = [0.0; 2];
    }

    /// θ_r, θ̇_r and θ̈_r for this period, given θ* and its rates [θ*, θ̇*, θ̈*]; the filter's input
    /// is held within ±`bound`. Then advances over h (semi-implicit Euler).
    pub fn step(&mut self, theta_star: [f64; 3], bound: f64, h: f64) -> [f64; 3] {
        let out = self.output(theta_star, bound);
        self.advance(out[2], h);
        out
    }

    /// θ_r, θ̇_r and θ̈_r now, given θ* and its rates; the state does not move until
    /// [`ThetaStarFilter::advance`] is handed θ̈_r and the time the period really lasted.
    pub fn output(&self, theta_star: [f64; 3], bound: f64) -> [f64; 3] {
        let w = self.omega;
        let [target, rate, acceleration] = theta_star;
        let input = (target + 2.0 * rate / w + acceleration / (w * w)).clamp(-bound, bound);
        let [r, r_dot] = self.state;
        let r_ddot = w * w * (input - r) - 2.0 * w * r_dot;
        [r, r_dot, r_ddot]
    }

    /// Advances over `dt` with the acceleration θ̈_r that [`ThetaStarFilter::output`] gave at
    /// the start of that time (semi-implicit Euler; nothing moves over a step of 0).
    pub fn advance(&mut self, r_ddot: f64, dt: f64) {
        let [r, r_dot] = self.state;
        let next_rate = r_dot + dt * r_ddot;
        self.state = [r + dt * next_rate, next_rate];
    }
}
