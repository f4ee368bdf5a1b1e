//! The gain check (docs/control.md, "Gain check"): stability of the pitch zero dynamics on σ = 0 and of the
//! observer error dynamics, computed from the model and the gains.

use nalgebra::Complex;
use thiserror::Error;

use crate::config::{Gains, Surface};
use crate::model::Model;

/// A gain that makes the closed loop unstable, named.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum GainFault {
    #[error("controller.lambda3 = {lambda3} is not above lambda3_crit = {critical:.4}: the pitch zero dynamics on sigma = 0 are unstable (eigenvalues {eig})")]
    Lambda3BelowCritical {
        lambda3: f64,
        critical: f64,
        eig: String,
    },
    #[error("controller.lambda3 = {lambda3} is not above lambda3_crit = {critical:.4} at the largest lean the compensated surface asks for, theta_star_max_rad + catch_up_lean_max_rad = {lean:.3} rad: its torque's denominator would change sign there")]
    Lambda3BelowCriticalAtLean {
        lambda3: f64,
        lean: f64,
        critical: f64,
    },
    #[error("controller.l1[{axis}] = {l1}, controller.l2[{axis}] = {l2}: observer error dynamics s^2 + l1 s + l2 are not Hurwitz (poles {poles})")]
    ObserverNotHurwitz {
        axis: usize,
        l1: f64,
        l2: f64,
        poles: String,
    },
    #[error("controller.l1[{axis}] = {l1}, controller.l2[{axis}] = {l2}: the observer discretised at {rate_hz} Hz is unstable (spectral radius {radius:.6} >= 1); raise rate_hz or lower the gains")]
    ObserverUnstableDiscrete {
        axis: usize,
        l1: f64,
        l2: f64,
        rate_hz: f64,
        radius: f64,
    },
}

/// The numbers behind the verdict.
#[derive(Debug, Clone, PartialEq)]
pub struct GainReport {
    /// g11 and g21 at θ = 0.
    pub g11: f64,
    pub g21: f64,
    /// λ3_crit = −g11/g21.
    pub lambda3_crit: f64,
    /// With the compensated surface: its largest lean θ*_max + θ_c and λ3_crit there
    /// (docs/compensated-surface.md §7).
    pub lambda3_crit_at_lean: Option<(f64, f64)>,
    /// Zero dynamics θ̈ = kθ − cθ̇ on σ = 0.
    pub k: f64,
    pub c: f64,
    /// Roots of s² + c·s − k.
    pub zero_dynamics: [Complex<f64>; 2],
    /// Roots of s² + L1,i·s + L2,i for each channel.
    pub observer_poles: [[Complex<f64>; 2]; 3],
    /// Spectral radius of the forward-Euler observer error map for each channel.
    pub observer_discrete_radius: [f64; 3],
    pub faults: Vec<GainFault>,
}

/// Roots of s² + b·s + c.
pub fn quadratic_roots(b: f64, c: f64) -> [Complex<f64>; 2] {
    let disc = b * b - 4.0 * c;
    if disc >= 0.0 {
        let r = disc.sqrt();
        [
            Complex::new((-b - r) / 2.0, 0.0),
            Complex::new((-b + r) / 2.0, 0.0),
        ]
    } else {
        let i = (-disc).sqrt() / 2.0;
        [Complex::new(-b / 2.0, -i), Complex::new(-b / 2.0, i)]
    }
}

fn fmt_roots(r: &[Complex<f64>; 2]) -> String {
    format!(
        "{:.4}{:+.4}i, {:.4}{:+.4}i",
        r[0].re, r[0].im, r[1].re, r[1].im
    )
}

fn hurwitz(r: &[Complex<f64>; 2]) -> bool {
    r.iter().all(|z| z.re < 0.0)
}

/// Checks `gains` for `model` at the control period `h`.
pub fn check(model: &Model, gains: &Gains, h: f64) -> GainReport {
    let d0 = model.dynamics(0.0, 0.0);
    let (a1, a2) = model.gravity_gradients();
    let (g11, g21) = (d0.g11, d0.g21);
    let (l2, l3) = (gains.lambda2, gains.lambda3);
    let den = g11 + l3 * g21;
    let k = (a2 * g11 - a1 * g21) / den;
    let c = g21 * l3 * l2 / den;
    let zero_dynamics = quadratic_roots(c, -k);
    let lambda3_crit = -g11 / g21;

    let mut faults = Vec::new();
    if !hurwitz(&zero_dynamics) {
        faults.push(GainFault::Lambda3BelowCritical {
            lambda3: l3,
            critical: lambda3_crit,
            eig: fmt_roots(&zero_dynamics),
        });
    }

    // The compensated surface leans up to θ*_max + θ_c, where λ3_crit(θ) = −g11(θ)/g21(θ) is
    // higher than upright: its torque's denominator w·g11 + λ3g21 keeps its sign only while λ3
    // stays above it.
    let lambda3_crit_at_lean = (gains.surface == Surface::Compensated).then(|| {
        let lean = gains.theta_star_max_rad + gains.catch_up_lean_max_rad;
        let d = model.dynamics(lean, 0.0);
        (lean, -d.g11 / d.g21)
    });
    if let Some((lean, critical)) = lambda3_crit_at_lean {
        if l3 <= critical {
            faults.push(GainFault::Lambda3BelowCriticalAtLean {
                lambda3: l3,
                lean,
                critical,
            });
        }
    }

    let mut observer_poles = [[Complex::new(0.0, 0.0); 2]; 3];
    let mut observer_discrete_radius = [0.0; 3];
    for axis in 0..3 {
        let (l1, l2) = (gains.l1[axis], gains.l2[axis]);
        let poles = quadratic_roots(l1, l2);
        observer_poles[axis] = poles;
        if !hurwitz(&poles) {
            faults.push(GainFault::ObserverNotHurwitz {
                axis,
                l1,
                l2,
                poles: fmt_roots(&poles),
            });
        }
        // Error map of the Euler-discretised observer: [D̃; Ḋ̃] ← [[1 − hL1, h], [−hL2, 1]]·[D̃; Ḋ̃].
        // Its characteristic polynomial is z² − (2 − hL1)z + (1 − hL1 + h²L2).
        let z = quadratic_roots(-(2.0 - h * l1), 1.0 - h * l1 + h * h * l2);
        let radius = z.iter().map(|z| z.norm()).fold(0.0, f64::max);
        observer_discrete_radius[axis] = radius;
        if radius >= 1.0 {
            faults.push(GainFault::ObserverUnstableDiscrete {
                axis,
                l1,
                l2,
                rate_hz: 1.0 / h,
                radius,
            });
        }
    }

    GainReport {
        g11,
        g21,
        lambda3_crit,
        lambda3_crit_at_lean,
        k,
        c,
        zero_dynamics,
        observer_poles,
        observer_discrete_radius,
        faults,
    }
}

impl GainReport {
    pub fn is_stable(&self) -> bool {
        self.faults.is_empty()
    }
}

impl std::fmt::Display for GainReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "g11(0) = {:.4}, g21(0) = {:.4}", self.g11, self.g21)?;
        writeln!(f, "lambda3_crit = {:.4}", self.lambda3_crit)?;
        if let Some((lean, critical)) = self.lambda3_crit_at_lean {
            writeln!(
                f,
                "lambda3_crit at the largest lean {lean:.3} rad = {critical:.4}"
            )?;
        }
        writeln!(
            f,
            "zero dynamics on sigma = 0: theta'' = {:.4} theta - {:.4} theta', eigenvalues {}",
            self.k,
            self.c,
            fmt_roots(&self.zero_dynamics)
        )?;
        for (axis, poles) in self.observer_poles.iter().enumerate() {
            writeln!(
                f,
                "observer channel {axis}: poles {}, discrete spectral radius {:.6}",
                fmt_roots(poles),
                self.observer_discrete_radius[axis]
            )?;
        }
        Ok(())
    }
}
