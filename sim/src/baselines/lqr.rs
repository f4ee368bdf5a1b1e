//! The LQR baseline: the velocity law (17) gives (v_c, ω_c); a discrete LQR designed on the
//! model linearised about upright holds z = [v − v_c, θ, θ̇] at 0 with Cθ = −K·z, and
//! ω − ω_c at 0 with Cδ = −k_ω(ω − ω_c) (docs/controller-study.md, "LQR").

use nalgebra::{Matrix1, SMatrix, Vector3};

use super::riccati::{dare, pitch_linearisation, zoh, RiccatiError};
use control::controller::{ControlOutput, Measurement};
use control::kinematics::{pose_error, velocity_law, RefSample};
use control::model::Model;
use control::TrackingLaw;
use control::{Gains, Limits};

/// Weights of the quadratic cost ∫ zᵀQz + uᵀRu dt, diagonal, per channel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LqrWeights {
    /// Diagonal of Q for z = [v − v_c (m/s), θ (rad), θ̇ (rad/s)].
    pub q_pitch: [f64; 3],
    /// R for Cθ (N·m).
    pub r_pitch: f64,
    /// Q for ω − ω_c (rad/s).
    pub q_yaw: f64,
    /// R for Cδ (N·m).
    pub r_yaw: f64,
}

impl Default for LqrWeights {
    /// Bryson's rule, 1/(acceptable excursion)²: 0.1 m/s of speed error, 0.05 rad of lean,
    /// 0.5 rad/s of pitch rate, 0.5 N·m of Cθ; in yaw 0.05 rad/s against 0.1 N·m of Cδ. For
    /// `deploy/config/robot.toml` at 1 kHz: K ≈ [−4.79, −15.6, −2.29], pitch poles ≈ −72, −8.9,
    /// −2.3 rad/s; k_ω ≈ 1.92, yaw pole ≈ −74 rad/s.
    fn default() -> Self {
        Self {
            q_pitch: [100.0, 400.0, 4.0],
            r_pitch: 4.0,
            q_yaw: 400.0,
            r_yaw: 100.0,
        }
    }
}

impl LqrWeights {
    fn validate(&self) -> Result<(), RiccatiError> {
        let named = [
            ("q_pitch[0]", self.q_pitch[0]),
            ("q_pitch[1]", self.q_pitch[1]),
            ("q_pitch[2]", self.q_pitch[2]),
            ("r_pitch", self.r_pitch),
            ("q_yaw", self.q_yaw),
            ("r_yaw", self.r_yaw),
        ];
        match named.iter().find(|(_, v)| !(v.is_finite() && *v > 0.0)) {
            Some(&(name, value)) => Err(RiccatiError::Weight { name, value }),
            None => Ok(()),
        }
    }
}

/// The LQR tracking controller. Stateless between periods.
#[derive(Debug, Clone)]
pub struct Lqr {
    gains: Gains,
    limit: f64,
    h: f64,
    k_pitch: [f64; 3],
    k_yaw: f64,
}

impl Lqr {
    /// Designs both channels on `model` (the controller's model, not necessarily the plant's)
    /// for the period `period_s`; `gains` supplies λ1, β1, β2 of (17).
    pub fn new(
        model: &Model,
        gains: Gains,
        limits: Limits,
        period_s: f64,
        weights: &LqrWeights,
    ) -> Result<Self, RiccatiError> {
        weights.validate()?;
        let (a, b) = pitch_linearisation(model);
        let (phi, gamma) = zoh(&a, &b, period_s);
        let q = SMatrix::<f64, 3, 3>::from_diagonal(&Vector3::from(weights.q_pitch));
        let (_, k) = dare(&phi, &gamma, &q, &Matrix1::new(weights.r_pitch))?;

        // ω̇ = g32·Cδ: an integrator.
        let (phi_y, gamma_y) = zoh(&Matrix1::new(0.0), &Matrix1::new(model.g32()), period_s);
        let (_, k_y) = dare(
            &phi_y,
            &gamma_y,
            &Matrix1::new(weights.q_yaw),
            &Matrix1::new(weights.r_yaw),
        )?;
        Ok(Self {
            gains,
            limit: limits.torque_per_wheel_nm,
            h: period_s,
            k_pitch: [k[0], k[1], k[2]],
            k_yaw: k_y[0],
        })
    }

    /// K of Cθ = −K·[v − v_c, θ, θ̇].
    pub fn pitch_gain(&self) -> [f64; 3] {
        self.k_pitch
    }

    /// k_ω of Cδ = −k_ω(ω − ω_c).
    pub fn yaw_gain(&self) -> f64 {
        self.k_yaw
    }
}

impl TrackingLaw for Lqr {
    fn step(&mut self, m: &Measurement, r: &RefSample) -> ControlOutput {
        let error = pose_error(m.pose, r.pose);
        let command = velocity_law(error, r, &self.gains);
        let k = &self.k_pitch;
        let c_theta = -(k[0] * (m.v - command.v_c) + k[1] * m.theta + k[2] * m.theta_dot);
        let c_delta = -self.k_yaw * (m.omega - command.omega_c);
        super::output(error, command, c_theta, c_delta, self.limit)
    }

    fn period(&self) -> f64 {
        self.h
    }

    fn reset(&mut self) {}
}

#[cfg(test)]
mod tests {
    use super::*;
    use control::paper_defaults;

    #[test]
    fn gains_have_the_signs_of_a_balancing_robot() {
        let cfg = paper_defaults();
        let lqr = Lqr::new(
            &Model::new(cfg.robot),
            cfg.gains,
            cfg.limits,
            cfg.period(),
            &LqrWeights::default(),
        )
        .unwrap();
        let [kv, kth, kthd] = lqr.pitch_gain();
        // A forward lean (θ > 0) or a forward pitch rate needs a forward torque to drive the
        // wheels under the body: Cθ = −K·z must grow with θ, so K[1], K[2] < 0. Going too fast
        // (v > v_c) first needs the body tipped back, i.e. a further forward torque: K[0] < 0.
        assert!(
            kth < 0.0 && kthd < 0.0 && kv < 0.0,
            "{:?}",
            lqr.pitch_gain()
        );
        assert!(lqr.yaw_gain() > 0.0);
    }

    #[test]
    fn non_positive_weights_are_named() {
        let cfg = paper_defaults();
        let weights = LqrWeights {
            r_yaw: 0.0,
            ..LqrWeights::default()
        };
        let err = Lqr::new(
            &Model::new(cfg.robot),
            cfg.gains,
            cfg.limits,
            cfg.period(),
            &weights,
        )
        .unwrap_err();
        assert!(err.to_string().contains("r_yaw"), "{err}");
    }
}
