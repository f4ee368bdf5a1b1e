//! Linear–quadratic design for the LQR baseline: the model (1) linearised about upright, its
//! zero-order-hold discretisation and the discrete algebraic Riccati equation (DARE), solved by
//! iterating the Riccati difference equation to its fixed point (docs/controller-study.md, "LQR").

use nalgebra::{DMatrix, SMatrix, Vector3};
use thiserror::Error;

use control::model::Model;

/// Why an LQR design failed.
#[derive(Debug, Error, PartialEq)]
pub enum RiccatiError {
    #[error("a weight is not finite and > 0: {name} = {value}")]
    Weight { name: &'static str, value: f64 },
    #[error("the Riccati iteration did not settle in {iterations} iterations (relative change {change:e})")]
    NoConvergence { iterations: usize, change: f64 },
    #[error("R + ΓᵀPΓ is singular")]
    Singular,
    #[error("the designed closed loop is unstable (spectral radius {radius})")]
    Unstable { radius: f64 },
}

/// Relative change of P below which the iteration has converged.
const TOLERANCE: f64 = 1e-12;
/// At 1 kHz the slowest closed-loop mode contracts P by ≈ e^{−2|p|h} per iteration; this bound
/// covers modes down to |p| ≈ 0.02 rad/s.
const MAX_ITERATIONS: usize = 1_000_000;

/// The pitch–translation part of (1) linearised about θ = θ̇ = 0: d/dt [v, θ, θ̇] =
/// A·[v, θ, θ̇] + B·Cθ with A = [[0, a1, 0], [0, 0, 1], [0, a2, 0]], B = [g11(0), 0, g21(0)]
/// (f1 ≈ a1θ and f2 ≈ a2θ; the θ̇² terms are second order).
pub fn pitch_linearisation(model: &Model) -> (SMatrix<f64, 3, 3>, Vector3<f64>) {
    let (a1, a2) = model.gravity_gradients();
    let d = model.dynamics(0.0, 0.0);
    #[rustfmt::skip]
    let a = SMatrix::<f64, 3, 3>::new(
        0.0, a1, 0.0,
        0.0, 0.0, 1.0,
        0.0, a2, 0.0,
    );
    (a, Vector3::new(d.g11, 0.0, d.g21))
}

/// Zero-order-hold discretisation of ẋ = Ax + Bu over h: x⁺ = Φx + Γu with Φ = e^{Ah} and
/// Γ = ∫₀ʰ e^{As}ds·B, read off the exponential of the augmented matrix [[A, B], [0, 0]]·h.
pub fn zoh<const N: usize, const M: usize>(
    a: &SMatrix<f64, N, N>,
    b: &SMatrix<f64, N, M>,
    h: f64,
) -> (SMatrix<f64, N, N>, SMatrix<f64, N, M>) {
    let mut aug = DMatrix::<f64>::zeros(N + M, N + M);
    aug.view_mut((0, 0), (N, N)).copy_from(&(a * h));
    aug.view_mut((0, N), (N, M)).copy_from(&(b * h));
    let e = aug.exp();
    (
        SMatrix::from_fn(|i, j| e[(i, j)]),
        SMatrix::from_fn(|i, j| e[(i, N + j)]),
    )
}

/// The stabilising solution P of the DARE P = Q + ΦᵀPΦ − ΦᵀPΓ(R + ΓᵀPΓ)⁻¹ΓᵀPΦ and the gain
/// K = (R + ΓᵀPΓ)⁻¹ΓᵀPΦ of u = −Kx, iterating the difference equation from P = Q.
/// Refuses a result whose closed loop Φ − ΓK is not stable.
pub fn dare<const N: usize, const M: usize>(
    phi: &SMatrix<f64, N, N>,
    gamma: &SMatrix<f64, N, M>,
    q: &SMatrix<f64, N, N>,
    r: &SMatrix<f64, M, M>,
) -> Result<(SMatrix<f64, N, N>, SMatrix<f64, M, N>), RiccatiError> {
    let gain = |p: &SMatrix<f64, N, N>| -> Result<SMatrix<f64, M, N>, RiccatiError> {
        let s = r + gamma.transpose() * p * gamma;
        let s_inv = s.try_inverse().ok_or(RiccatiError::Singular)?;
        Ok(s_inv * gamma.transpose() * p * phi)
    };
    let mut p = *q;
    let mut change = f64::INFINITY;
    for _ in 0..MAX_ITERATIONS {
        let k = gain(&p)?;
        let next = q + phi.transpose() * p * (phi - gamma * k);
        // Symmetrised so rounding does not accumulate an antisymmetric part.
        let next = 0.5 * (next + next.transpose());
        change = (next - p).norm() / next.norm().max(f64::MIN_POSITIVE);
        p = next;
        if change < TOLERANCE {
            let k = gain(&p)?;
            let radius = spectral_radius(&(phi - gamma * k));
            // Also refuses a NaN radius.
            if radius.is_nan() || radius >= 1.0 {
                return Err(RiccatiError::Unstable { radius });
            }
            return Ok((p, k));
        }
    }
    Err(RiccatiError::NoConvergence {
        iterations: MAX_ITERATIONS,
        change,
    })
}

/// Largest |eigenvalue| of a square matrix.
pub fn spectral_radius<const N: usize>(m: &SMatrix<f64, N, N>) -> f64 {
    // Through a dynamic matrix: the eigen-decomposition is not implemented for generic const sizes.
    DMatrix::from_fn(N, N, |i, j| m[(i, j)])
        .complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix1, Matrix2, Vector2};

    #[test]
    fn scalar_dare_matches_its_closed_form() {
        // x⁺ = ax + bu: clearing the denominator of the DARE leaves b²p² + (r(1 − a²) − qb²)p − qr = 0.
        let (a, b, q, r) = (1.02, 0.3, 2.0, 0.5);
        let (p, k) = dare(
            &Matrix1::new(a),
            &Matrix1::new(b),
            &Matrix1::new(q),
            &Matrix1::new(r),
        )
        .unwrap();
        let (qa, qb, qc) = (b * b, r * (1.0 - a * a) - q * b * b, -q * r);
        let expected = (-qb + (qb * qb - 4.0 * qa * qc).sqrt()) / (2.0 * qa);
        assert!(
            (p[0] - expected).abs() < 1e-9 * expected,
            "{} vs {expected}",
            p[0]
        );
        assert!((k[0] - a * b * expected / (r + b * b * expected)).abs() < 1e-9);
    }

    #[test]
    fn fine_discretisation_approaches_the_continuous_double_integrator_gain() {
        // ẍ = u with Q = diag(q1, q2), R = r: the continuous LQR gain is
        // K = [√(q1/r), √(q2/r + 2√(q1/r))].
        let a = Matrix2::new(0.0, 1.0, 0.0, 0.0);
        let b = Vector2::new(0.0, 1.0);
        let (q1, q2, r) = (4.0, 1.0, 0.25);
        let (phi, gamma) = zoh(&a, &b, 1e-3);
        let (_, k) = dare(
            &phi,
            &gamma,
            &Matrix2::new(q1 * 1e-3, 0.0, 0.0, q2 * 1e-3),
            &Matrix1::new(r * 1e-3),
        )
        .unwrap();
        let k1 = (q1 / r).sqrt();
        let k2 = (q2 / r + 2.0 * k1).sqrt();
        assert!((k[0] - k1).abs() < 0.01 * k1, "{} vs {k1}", k[0]);
        assert!((k[1] - k2).abs() < 0.01 * k2, "{} vs {k2}", k[1]);
    }

    #[test]
    fn zoh_of_the_double_integrator_is_exact() {
        let a = Matrix2::new(0.0, 1.0, 0.0, 0.0);
        let b = Vector2::new(0.0, 1.0);
        let h = 0.1;
        let (phi, gamma) = zoh(&a, &b, h);
        assert!((phi - Matrix2::new(1.0, h, 0.0, 1.0)).norm() < 1e-12);
        assert!((gamma - Vector2::new(h * h / 2.0, h)).norm() < 1e-12);
    }

    #[test]
    fn the_upright_robot_is_open_loop_unstable_and_the_lqr_stabilises_it() {
        let model = Model::new(control::paper_defaults().robot);
        let (a, b) = pitch_linearisation(&model);
        let (phi, gamma) = zoh(&a, &b, 1e-3);
        assert!(
            spectral_radius(&phi) > 1.0,
            "the inverted pendulum must be unstable"
        );
        let q = SMatrix::<f64, 3, 3>::from_diagonal(&Vector3::new(100.0, 400.0, 4.0));
        let (p, k) = dare(&phi, &gamma, &q, &Matrix1::new(4.0)).unwrap();
        assert!(spectral_radius(&(phi - gamma * k)) < 1.0);
        // P is the fixed point of the Riccati map.
        let s = Matrix1::new(4.0) + gamma.transpose() * p * gamma;
        let residual = q + phi.transpose() * p * phi
            - phi.transpose() * p * gamma * s.try_inverse().unwrap() * gamma.transpose() * p * phi
            - p;
        assert!(
            residual.norm() < 1e-8 * p.norm(),
            "residual {}",
            residual.norm()
        );
    }
}
