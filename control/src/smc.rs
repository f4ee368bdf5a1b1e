//! Sliding surfaces (29)–(31), (37) and the sliding-mode torques (33), (39); the compensated
//! surface of docs/compensated-surface.md.

use crate::config::{Gains, Switching};
use crate::model::Dynamics;

/// The switching function that stands for sign(·) in (33) and (39).
pub fn switch(kind: Switching, x: f64, boundary_layer: f64) -> f64 {
    match kind {
        Switching::Sign => {
            if x > 0.0 {
                1.0
            } else if x < 0.0 {
                -1.0
            } else {
                0.0
            }
        }
        Switching::Sat => (x / boundary_layer).clamp(-1.0, 1.0),
        Switching::Tanh => (x / boundary_layer).tanh(),
    }
}

/// σ = σ1 + λ3·σ2 of (31), with σ1 = ẋ − v_c (29) and σ2 = θ̇ + λ2θ (30).
pub fn sigma(v: f64, v_c: f64, theta: f64, theta_dot: f64, lambda2: f64, lambda3: f64) -> f64 {
    (v - v_c) + lambda3 * (theta_dot + lambda2 * theta)
}

/// χ of (33). Misprint 2 corrected: χ = −f1 − λ3f2 + v̇_c − λ2λ3θ̇ (the paper prints +λ2λ3θ̇,
/// with which (34) does not follow from (32)).
pub fn chi(dyn_: &Dynamics, vc_dot: f64, theta_dot: f64, lambda2: f64, lambda3: f64) -> f64 {
    -dyn_.f1 - lambda3 * dyn_.f2 + vc_dot - lambda2 * lambda3 * theta_dot
}

/// The speed term of the compensated surface and its slope (docs/compensated-surface.md (E7)):
/// E·tanh((ẋ − v_c)/E) and w = 1 − tanh²((ẋ − v_c)/E), with E = λ2λ3·`catch_up_lean_max`, so
/// that on σ = 0 the lean spent on a speed error stays within ±`catch_up_lean_max`.
pub fn shaped_speed_error(
    v: f64,
    v_c: f64,
    catch_up_lean_max: f64,
    lambda2: f64,
    lambda3: f64,
) -> (f64, f64) {
    let e_max = lambda2 * lambda3 * catch_up_lean_max;
    let t = ((v - v_c) / e_max).tanh();
    (e_max * t, 1.0 - t * t)
}

/// σ of the compensated surface (docs/compensated-surface.md (E7)):
/// E·tanh((ẋ − v_c)/E) + λ3((θ̇ − θ̇*) + λ2(θ − θ*)), the speed term from [`shaped_speed_error`].
pub fn sigma_compensated(
    speed_term: f64,
    theta: f64,
    theta_dot: f64,
    theta_star: f64,
    theta_star_dot: f64,
    lambda2: f64,
    lambda3: f64,
) -> f64 {
    speed_term + lambda3 * ((theta_dot - theta_star_dot) + lambda2 * (theta - theta_star))
}

/// χ of the compensated surface (docs/compensated-surface.md (E9)):
/// −w·f1 − λ3f2 + w·v̇_c − λ2λ3θ̇ + λ2λ3θ̇* + λ3θ̈*, with w the slope of the speed term and θ̇*,
/// θ̈* the feed-forward rates of θ*. With w = 1 and θ̈* = 0 it is χ of (33) + λ2λ3θ̇*.
pub fn chi_compensated(
    dyn_: &Dynamics,
    w: f64,
    vc_dot: f64,
    theta_dot: f64,
    theta_star_rates: [f64; 2],
    lambda2: f64,
    lambda3: f64,
) -> f64 {
    let [theta_star_dot, theta_star_ddot] = theta_star_rates;
    -w * dyn_.f1 - lambda3 * dyn_.f2 + w * vc_dot - lambda2 * lambda3 * theta_dot
        + lambda2 * lambda3 * theta_star_dot
        + lambda3 * theta_star_ddot
}

/// Cθ on the compensated surface (docs/compensated-surface.md (E9), which gives (E10)):
/// (−k1σ − k2·sw(σ) + χ − w·d̂1 − λ3d̂2) / (w·g11 + λ3g21); with w = 1 it is (33).
pub fn c_theta_compensated(
    dyn_: &Dynamics,
    w: f64,
    sigma: f64,
    sw: f64,
    chi: f64,
    d_hat: [f64; 3],
    gains: &Gains,
) -> f64 {
    let (k1, k2, lambda3) = (gains.k1, gains.k2, gains.lambda3);
    (-k1 * sigma - k2 * sw + chi - w * d_hat[0] - lambda3 * d_hat[1])
        / (w * dyn_.g11 + lambda3 * dyn_.g21)
}

/// χ as the paper prints it, kept to show that it breaks (34) (the paper's claims are checked
/// against it in `sim/tests/paper_claims.rs`); no controller uses it.
pub fn chi_printed(
    dyn_: &Dynamics,
    vc_dot: f64,
    theta_dot: f64,
    lambda2: f64,
    lambda3: f64,
) -> f64 {
    -dyn_.f1 - lambda3 * dyn_.f2 + vc_dot + lambda2 * lambda3 * theta_dot
}

/// Cθ of (33): (−k1σ − k2·sw(σ) + χ − d̂1 − λ3d̂2) / (g11 + λ3g21), the compensated form at
/// w = 1 (which multiplies exactly: the paper's path computes what it did on its own).
pub fn c_theta(
    dyn_: &Dynamics,
    sigma: f64,
    sw: f64,
    chi: f64,
    d_hat: [f64; 3],
    gains: &Gains,
) -> f64 {
    c_theta_compensated(dyn_, 1.0, sigma, sw, chi, d_hat, gains)
}

/// s = ω − ω_c of (37).
pub fn s_yaw(omega: f64, omega_c: f64) -> f64 {
    omega - omega_c
}

/// Cδ of (39): (−k3·s − k4·sw(s) − d̂3 + ω̇_c) / g32.
pub fn c_delta(g32: f64, s: f64, sw: f64, d3_hat: f64, omega_c_dot: f64, k3: f64, k4: f64) -> f64 {
    (-k3 * s - k4 * sw - d3_hat + omega_c_dot) / g32
}

/// Per-wheel torques after the limit, and the (Cθ, Cδ) they amount to.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct WheelTorques {
    /// τ_right = Cθ + Cδ, clamped.
    pub right: f64,
    /// τ_left = Cθ − Cδ, clamped.
    pub left: f64,
    /// True when either wheel hit the limit.
    pub saturated: bool,
}

impl WheelTorques {
    /// The decoupling (docs/control.md, "Model (1)–(5)"): τ_right = Cθ + Cδ, τ_left = Cθ − Cδ, each within ±limit.
    pub fn split(c_theta: f64, c_delta: f64, limit: f64) -> Self {
        Self::split_within(c_theta, c_delta, [limit, limit])
    }

    /// [`WheelTorques::split`] with a limit per wheel (right, left): a derated wheel's.
    pub fn split_within(c_theta: f64, c_delta: f64, limits: [f64; 2]) -> Self {
        let [right, left] = crate::model::Torques { c_theta, c_delta }.per_wheel();
        let (r, l) = (
            right.clamp(-limits[0], limits[0]),
            left.clamp(-limits[1], limits[1]),
        );
        Self {
            right: r,
            left: l,
            saturated: r != right || l != left,
        }
    }

    /// The torques the wheels actually apply, as (Cθ, Cδ).
    pub fn applied(&self) -> crate::model::Torques {
        crate::model::Torques::from_wheels([self.right, self.left])
    }
}
