//! The disturbance observers: the paper's nonlinear disturbance observer (23) with linear
//! K1 = L1·x̄2, K2 = L2·x̄2, so that L1 and L2 are constant diagonal matrices (the paper's
//! Remark 1), and a generalised proportional-integral (GPI) observer that also estimates D̈
//! (docs/compensated-surface.md §3). Both are discretised by forward Euler once per control
//! period.

use nalgebra::Vector3;

use crate::config::ObserverKind;

/// Observer state ξ1, ξ2 of (23), one entry per channel (v, θ̇, ω).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observer {
    l1: Vector3<f64>,
    l2: Vector3<f64>,
    xi1: Vector3<f64>,
    xi2: Vector3<f64>,
}

/// D̂ and the estimates of its first two derivatives.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Estimate {
    pub d_hat: [f64; 3],
    pub d_dot_hat: [f64; 3],
    /// The estimate of D̈: zero from the observer (23), which models D as a ramp.
    pub d_ddot_hat: [f64; 3],
}

impl Observer {
    pub fn new(l1: [f64; 3], l2: [f64; 3]) -> Self {
        Self {
            l1: l1.into(),
            l2: l2.into(),
            xi1: Vector3::zeros(),
            xi2: Vector3::zeros(),
        }
    }

    /// Sets ξ so that D̂ = 0 and Ḋ̂ = 0 at the velocities x̄2 (the paper's initial condition).
    pub fn reset(&mut self, x2: [f64; 3]) {
        let x2 = Vector3::from(x2);
        self.xi1 = -self.l1.component_mul(&x2);
        self.xi2 = -self.l2.component_mul(&x2);
    }

    /// D̂ = ξ1 + L1·x̄2 and Ḋ̂ = ξ2 + L2·x̄2 of (23).
    pub fn estimate(&self, x2: [f64; 3]) -> Estimate {
        let x2 = Vector3::from(x2);
        Estimate {
            d_hat: (self.xi1 + self.l1.component_mul(&x2)).into(),
            d_dot_hat: (self.xi2 + self.l2.component_mul(&x2)).into(),
            d_ddot_hat: [0.0; 3],
        }
    }

    /// Advances ξ over one period h, given F(x̄) + G(x̄)·u with u the torques **actually applied**
    /// over that period (after saturation; otherwise the estimate winds up), and the estimate at
    /// its start: ξ̇1 = −L1(F + Gu + D̂) + Ḋ̂, ξ̇2 = −L2(F + Gu + D̂).
    pub fn advance(&mut self, f_plus_gu: [f64; 3], at_start: &Estimate, h: f64) {
        let predicted = Vector3::from(f_plus_gu) + Vector3::from(at_start.d_hat);
        self.xi1 += h * (Vector3::from(at_start.d_dot_hat) - self.l1.component_mul(&predicted));
        self.xi2 -= h * self.l2.component_mul(&predicted);
    }
}

/// A GPI observer (an extended-state observer) of each channel ẋ = F + G·u + D of (1), x one
/// of x̄2 = [ẋ, θ̇, δ̇]: D is modelled as a polynomial of degree two (D⃛ = 0), and the states
/// z = [x̂, D̂, Ḋ̂, D̈̂] follow
///
/// ```text
/// ż0 = F + G·u + z1 + b0·e,   ż1 = z2 + b1·e,   ż2 = z3 + b2·e,   ż3 = b3·e,   e = x − z0
/// ```
///
/// With b = (4p, 6p², 4p³, p⁴) the error has the characteristic polynomial (s + p)⁴, and
/// D̃(s)/D(s) = s³(s + 4p)/(s + p)⁴: no error on a constant, a ramp or a parabola, and
/// ≈ 4(ω/p)³ of a sinusoid at ω ≪ p (the observer (23) leaves ω²/L2). D̂ has no direct path
/// from the measurement: its noise is filtered by the innovation's integrators, where (23)
/// passes L1 times the measurement noise straight through (docs/compensated-surface.md §3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpiObserver {
    b: [f64; 4],
    /// One [x̂, D̂, Ḋ̂, D̈̂] per channel.
    z: [[f64; 4]; 3],
}

impl GpiObserver {
    /// All four error poles at −`bandwidth` rad/s.
    pub fn new(bandwidth: f64) -> Self {
        let p = bandwidth;
        Self {
            b: [4.0 * p, 6.0 * p * p, 4.0 * p * p * p, p * p * p * p],
            z: [[0.0; 4]; 3],
        }
    }

    /// The gains b0–b3.
    pub fn gains(&self) -> [f64; 4] {
        self.b
    }

    /// x̂ = x̄2 and D̂ = Ḋ̂ = D̈̂ = 0.
    pub fn reset(&mut self, x2: [f64; 3]) {
        for (z, x) in self.z.iter_mut().zip(x2) {
            *z = [x, 0.0, 0.0, 0.0];
        }
    }

    pub fn estimate(&self) -> Estimate {
        let pick = |k: usize| [self.z[0][k], self.z[1][k], self.z[2][k]];
        Estimate {
            d_hat: pick(1),
            d_dot_hat: pick(2),
            d_ddot_hat: pick(3),
        }
    }

    /// Advances z over one period h, given F + G·u with the torques actually applied and the
    /// velocities x̄2 measured at the period's start.
    pub fn advance(&mut self, f_plus_gu: [f64; 3], x2: [f64; 3], h: f64) {
        let b = self.b;
        for ((z, fgu), x) in self.z.iter_mut().zip(f_plus_gu).zip(x2) {
            let e = x - z[0];
            let [z0, z1, z2, z3] = *z;
            *z = [
                z0 + h * (fgu + z1 + b[0] * e),
                z1 + h * (z2 + b[1] * e),
                z2 + h * (z3 + b[2] * e),
                z3 + h * b[3] * e,
            ];
        }
    }
}

/// The observer a controller runs, chosen by `controller.observer`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DisturbanceObserver {
    /// The paper's (23).
    Ndo(Observer),
    Gpi(GpiObserver),
}

impl DisturbanceObserver {
    /// The observer of `kind` with the gains of `gains`.
    pub fn new(kind: ObserverKind, l1: [f64; 3], l2: [f64; 3], gpi_bandwidth: f64) -> Self {
        match kind {
            ObserverKind::Ndo => Self::Ndo(Observer::new(l1, l2)),
            ObserverKind::Gpi => Self::Gpi(GpiObserver::new(gpi_bandwidth)),
        }
    }

    /// Starts from D̂ = 0 (and its derivatives) at the velocities x̄2.
    pub fn reset(&mut self, x2: [f64; 3]) {
        match self {
            Self::Ndo(o) => o.reset(x2),
            Self::Gpi(o) => o.reset(x2),
        }
    }

    /// The estimate at the start of a period, whose measured velocities are x̄2.
    pub fn estimate(&self, x2: [f64; 3]) -> Estimate {
        match self {
            Self::Ndo(o) => o.estimate(x2),
            Self::Gpi(o) => o.estimate(),
        }
    }

    /// Advances over one period h; `at_start` is what [`DisturbanceObserver::estimate`] gave for
    /// the measured x̄2.
    pub fn advance(&mut self, f_plus_gu: [f64; 3], x2: [f64; 3], at_start: &Estimate, h: f64) {
        match self {
            Self::Ndo(o) => o.advance(f_plus_gu, at_start, h),
            Self::Gpi(o) => o.advance(f_plus_gu, x2, h),
        }
    }
}
