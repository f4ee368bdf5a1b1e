//! The PID cascade robot builders commonly use, under the velocity law (17): speed error → pitch
//! set-point (PI), pitch → Cθ (PID, derivative on the measured rate), yaw-rate error → Cδ (PI)
//! (docs/controller-study.md, "PID cascade").

use control::controller::{ControlOutput, Measurement};
use control::kinematics::{pose_error, velocity_law, RefSample};
use control::TrackingLaw;
use control::{Gains, Limits};

/// Gains of the cascade.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PidGains {
    /// Outer loop θ_sp = kp_v·(v_c − v) + ki_v·∫(v_c − v)dt, rad/(m/s) and rad/m.
    pub kp_v: f64,
    pub ki_v: f64,
    /// |θ_sp| limit, rad; also the clamp of the outer integral term.
    pub theta_sp_max: f64,
    /// Inner loop Cθ = kp_θ·(θ − θ_sp) + ki_θ·∫(θ − θ_sp)dt + kd_θ·θ̇, N·m/rad, N·m/(rad·s),
    /// N·m·s/rad.
    pub kp_theta: f64,
    pub ki_theta: f64,
    pub kd_theta: f64,
    /// Yaw loop Cδ = kp_ω·(ω_c − ω) + ki_ω·∫(ω_c − ω)dt, N·m·s/rad and N·m/rad.
    pub kp_omega: f64,
    pub ki_omega: f64,
}

impl Default for PidGains {
    /// Tuned for `deploy/config/robot.toml` (docs/controller-study.md, "PID cascade"): the inner
    /// loop puts the pitch poles near ωn ≈ 10 rad/s, ζ ≈ 0.8 (the linearised θ̈ = a2θ + g21Cθ with
    /// a2 ≈ 60 s⁻², g21 ≈ −57), the speed loop about five times slower, the yaw loop's pole
    /// near −10 rad/s like k3 of (39).
    fn default() -> Self {
        Self {
            kp_v: 0.25,
            ki_v: 0.1,
            theta_sp_max: 0.3,
            kp_theta: 3.0,
            ki_theta: 0.0,
            kd_theta: 0.3,
            kp_omega: 0.26,
            ki_omega: 0.5,
        }
    }
}

/// The PID cascade with its integrators.
#[derive(Debug, Clone)]
pub struct Pid {
    gains: Gains,
    pid: PidGains,
    limit: f64,
    h: f64,
    /// ∫(v_c − v)dt, ∫(θ − θ_sp)dt, ∫(ω_c − ω)dt.
    integral: [f64; 3],
}

impl Pid {
    /// `gains` supplies λ1, β1, β2 of (17).
    pub fn new(gains: Gains, pid: PidGains, limits: Limits, period_s: f64) -> Self {
        Self {
            gains,
            pid,
            limit: limits.torque_per_wheel_nm,
            h: period_s,
            integral: [0.0; 3],
        }
    }

    /// Integrates `e` into `integral[i]`, clamped so that `ki·integral` stays within `bound`
    /// (anti-windup).
    fn integrate(&mut self, i: usize, e: f64, ki: f64, bound: f64, dt: f64) -> f64 {
        if ki == 0.0 {
            return 0.0;
        }
        let lim = bound / ki.abs();
        self.integral[i] = (self.integral[i] + dt * e).clamp(-lim, lim);
        ki * self.integral[i]
    }
}

impl TrackingLaw for Pid {
    fn step(&mut self, m: &Measurement, r: &RefSample) -> ControlOutput {
        self.step_timed(m, r, self.h)
    }

    /// The integrators take the step the period had.
    fn step_timed(&mut self, m: &Measurement, r: &RefSample, dt: f64) -> ControlOutput {
        let error = pose_error(m.pose, r.pose);
        let command = velocity_law(error, r, &self.gains);
        let p = self.pid;

        // Leaning forward accelerates the robot, so a positive speed error asks for θ_sp > 0.
        let e_v = command.v_c - m.v;
        let i_v = self.integrate(0, e_v, p.ki_v, p.theta_sp_max, dt);
        let theta_sp = (p.kp_v * e_v + i_v).clamp(-p.theta_sp_max, p.theta_sp_max);

        // A forward torque pitches the body back (g21 < 0): lean beyond θ_sp → forward torque.
        let e_theta = m.theta - theta_sp;
        let i_theta = self.integrate(1, e_theta, p.ki_theta, self.limit, dt);
        let c_theta = p.kp_theta * e_theta + i_theta + p.kd_theta * m.theta_dot;

        let e_omega = command.omega_c - m.omega;
        let i_omega = self.integrate(2, e_omega, p.ki_omega, self.limit, dt);
        let c_delta = p.kp_omega * e_omega + i_omega;

        super::output(error, command, c_theta, c_delta, self.limit)
    }

    fn period(&self) -> f64 {
        self.h
    }

    fn reset(&mut self) {
        self.integral = [0.0; 3];
    }
}
